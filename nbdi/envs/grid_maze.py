"""A discrete grid maze (Gymnasium API) for the paper's count-based study (section 4.2).

Layouts are text: ``#`` wall, ``.`` free, ``S`` start, ``G`` goal (several allowed). The agent
occupies one free cell; ``Discrete(4)`` moves (0 up, 1 right, 2 down, 3 left) are 4-connected, a
move into a wall leaves it in place. The observation is the cell index ``row * width + col``.
Reward 1 and termination on reaching the goal of the episode.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import gymnasium as gym
import numpy as np

MOVES = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]])  # up, right, down, left
MOVE_NAMES = ("up", "right", "down", "left")

# The 8x8 study maze (inside a wall border): one start, three goals in different directions,
# corridors (one plausible move) and crossroads (several).
GRID8 = (
    "##########",
    "#S...#...#",
    "#.##.#.#.#",
    "#.#......#",
    "#.#.##.#G#",
    "#...#..#.#",
    "###.#.####",
    "#G..#....#",
    "#.#...#.G#",
    "##########",
)

# The larger maze of the appendix comparison (random starts and goals): 21x21 text cells with
# corridors, dead ends, loops and crossroads. Frozen as text so it never depends on an RNG's
# version; it is ``generate_layout(21, seed=0)`` as first generated.
GRID21 = (
    "#####################",
    "#...................#",
    "#.###.#.###########.#",
    "#...#...#.......#.#.#",
    "#.#.#######.#.#.#.#.#",
    "#.#.#.........#...#.#",
    "###.#.###.#########.#",
    "#...#...#.#.........#",
    "#.#####.###.#.###.###",
    "#.....#.....#...#...#",
    "#.#.#.#.###.#.#.#.#.#",
    "#.....#...#...#.#...#",
    "#.#####.#.#.###.###.#",
    "#.#.........#...#...#",
    "#.#.###.###.#.#.#.###",
    "#.#...#.......#.#...#",
    "#.###.#.#######.###.#",
    "#...#.#.#...#.#...#.#",
    "#.#.###.###.#.#.#.#.#",
    "#.#.........#...#...#",
    "#####################",
)

BUILTIN_LAYOUTS = {"grid8": GRID8, "grid21": GRID21}


@dataclass(frozen=True)
class Layout:
    rows: tuple[str, ...]

    def __post_init__(self):
        if not self.rows:
            raise ValueError("empty layout")
        widths = {len(r) for r in self.rows}
        if len(widths) != 1:
            raise ValueError(f"layout rows have different widths {sorted(widths)}")
        bad = set("".join(self.rows)) - set("#.SG")
        if bad:
            raise ValueError(f"layout has unknown characters {sorted(bad)} (use # . S G)")
        if not self.free.any():
            raise ValueError("layout has no free cell")

    @classmethod
    def from_text(cls, text: str) -> "Layout":
        return cls(tuple(line.rstrip("\n") for line in text.strip("\n").splitlines() if line.strip()))

    @classmethod
    def named(cls, name_or_path: str | Path) -> "Layout":
        """A built-in layout (``grid8``, ``grid21``) or a layout text file."""
        if str(name_or_path) in BUILTIN_LAYOUTS:
            return cls(BUILTIN_LAYOUTS[str(name_or_path)])
        return cls.from_file(name_or_path)

    @classmethod
    def from_file(cls, path: str | Path) -> "Layout":
        try:
            return cls.from_text(Path(path).read_text())
        except FileNotFoundError:
            raise ValueError(f"{path}: layout file not found (or use a built-in: "
                             f"{', '.join(BUILTIN_LAYOUTS)})") from None
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.rows), len(self.rows[0])

    @property
    def grid(self) -> np.ndarray:
        return np.array([list(r) for r in self.rows])

    @property
    def free(self) -> np.ndarray:
        return self.grid != "#"

    def cells_of(self, char: str) -> list[int]:
        g = self.grid
        return [int(i) for i in np.flatnonzero(g.ravel() == char)]

    @property
    def starts(self) -> list[int]:
        return self.cells_of("S")

    @property
    def goals(self) -> list[int]:
        return self.cells_of("G")

    @property
    def free_cells(self) -> np.ndarray:
        return np.flatnonzero(self.free.ravel())

    def rc(self, cell: int) -> tuple[int, int]:
        return divmod(int(cell), self.shape[1])

    def next_cells(self) -> np.ndarray:
        """``(H*W, 4)`` cell reached by each move from each cell (walls: stay in place)."""
        h, w = self.shape
        r, c = np.divmod(np.arange(h * w), w)
        nr = np.clip(r[:, None] + MOVES[None, :, 0], 0, h - 1)
        nc = np.clip(c[:, None] + MOVES[None, :, 1], 0, w - 1)
        nxt = nr * w + nc
        blocked = ~self.free.ravel()[nxt]
        return np.where(blocked, np.arange(h * w)[:, None], nxt)

    def distances_to(self, goal: int) -> np.ndarray:
        """Shortest-path distance (moves) from every cell to ``goal``; -1 where unreachable."""
        nxt = self.next_cells()
        dist = np.full(nxt.shape[0], -1, dtype=np.int64)
        dist[goal] = 0
        queue = deque([goal])
        while queue:  # moves are symmetric, so BFS from the goal gives distances to it
            u = queue.popleft()
            for v in nxt[u]:
                if v != u and dist[v] < 0:
                    dist[v] = dist[u] + 1
                    queue.append(v)
        return dist

    def is_connected(self) -> bool:
        cells = self.free_cells
        return bool((self.distances_to(int(cells[0]))[cells] >= 0).all())


def generate_layout(size: int, seed: int, *, loop_fraction: float = 0.15) -> Layout:
    """A random maze of ``size x size`` text cells (odd sizes; even ones are rounded up).

    A depth-first-search perfect maze on the odd lattice, then ``loop_fraction`` of the remaining
    inner walls between two corridors knocked down, so that the maze has loops and crossroads as
    well as corridors and dead ends. No ``S``/``G``: studies on it use random starts and goals.
    """
    if size < 5:
        raise ValueError(f"maze size must be >= 5, got {size}")
    n = size if size % 2 == 1 else size + 1
    rng = np.random.default_rng(seed)
    g = np.full((n, n), "#")
    k = (n - 1) // 2
    seen = np.zeros((k, k), bool)
    stack = [(int(rng.integers(k)), int(rng.integers(k)))]
    seen[stack[0]] = True
    g[2 * stack[0][0] + 1, 2 * stack[0][1] + 1] = "."
    while stack:
        r, c = stack[-1]
        nbrs = [(r + dr, c + dc) for dr, dc in MOVES if 0 <= r + dr < k and 0 <= c + dc < k
                and not seen[r + dr, c + dc]]
        if not nbrs:
            stack.pop()
            continue
        nr, nc = nbrs[int(rng.integers(len(nbrs)))]
        seen[nr, nc] = True
        g[2 * nr + 1, 2 * nc + 1] = "."
        g[r + nr + 1, c + nc + 1] = "."
        stack.append((nr, nc))
    # candidate walls between two free lattice cells (horizontal or vertical neighbours)
    cand = [(r, c) for r in range(1, n - 1) for c in range(1, n - 1) if g[r, c] == "#" and (
        (r % 2 == 1 and c % 2 == 0) or (r % 2 == 0 and c % 2 == 1))]
    rng.shuffle(cand)
    for r, c in cand[: int(loop_fraction * len(cand))]:
        g[r, c] = "."
    return Layout(tuple("".join(row) for row in g))


class GridMazeEnv(gym.Env):
    """Gymnasium env on a :class:`Layout`. ``reset(options={"start": cell, "goal": cell})``
    picks them explicitly; otherwise the layout's ``S`` (or a random free cell) and a random
    ``G`` (or a random free cell other than the start)."""

    metadata = {"render_modes": ["ansi"]}

    def __init__(self, layout: Layout | str | None = None, max_episode_steps: int = 200):
        if layout is None:
            layout = Layout(GRID8)
        elif isinstance(layout, str):
            layout = Layout.named(layout)
        self.layout = layout
        h, w = layout.shape
        self.observation_space = gym.spaces.Discrete(h * w)
        self.action_space = gym.spaces.Discrete(4)
        self.max_episode_steps = max_episode_steps
        self._next = layout.next_cells()
        self.cell = self.goal = 0
        self._t = 0

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        options = options or {}
        free = self.layout.free_cells
        starts = self.layout.starts or list(free)
        self.cell = int(options.get("start", starts[self.np_random.integers(len(starts))]))
        goals = self.layout.goals or [c for c in free if c != self.cell]
        self.goal = int(options.get("goal", goals[self.np_random.integers(len(goals))]))
        self._t = 0
        return self.cell, {"goal": self.goal, "position": self.layout.rc(self.cell)}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict]:
        self.cell = int(self._next[self.cell, int(action)])
        self._t += 1
        terminated = self.cell == self.goal
        truncated = self._t >= self.max_episode_steps and not terminated
        info = {"goal": self.goal, "position": self.layout.rc(self.cell), "success": terminated}
        return self.cell, float(terminated), terminated, truncated, info

    def render(self) -> list[str]:
        g = self.layout.grid.copy()
        g[g == "S"] = "."
        g.ravel()[self.goal] = "G"
        g.ravel()[self.cell] = "A"
        return "\n".join("".join(r) for r in g)


def shortest_path_moves(layout: Layout, goal: int) -> np.ndarray:
    """``(H*W, 4)`` bool: the moves that lie on a shortest path to ``goal`` from each cell."""
    dist = layout.distances_to(goal)
    nxt = layout.next_cells()
    d_next = dist[nxt]
    return (d_next >= 0) & (d_next == dist[:, None] - 1) & (dist[:, None] > 0)


class ShortestPathExpert:
    """Goal-reaching expert: in each cell a uniformly random move among those on a shortest path
    to the goal (so never into a wall). Shortest-path tables are cached per goal."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self._next = layout.next_cells()
        self._tables: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _table(self, goal: int) -> tuple[np.ndarray, np.ndarray]:
        if goal not in self._tables:
            self._tables[goal] = (self.layout.distances_to(goal), shortest_path_moves(self.layout, goal))
        return self._tables[goal]

    def act(self, cell: int, goal: int, rng: np.random.Generator) -> int:
        options = np.flatnonzero(self._table(goal)[1][cell])
        if len(options) == 0:
            raise ValueError(f"no move towards goal {self.layout.rc(goal)} from {self.layout.rc(cell)}")
        return int(options[rng.integers(len(options))])

    def trajectory(self, start: int, goal: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``(cells (T+1,), actions (T,))`` from ``start`` to ``goal``."""
        dist, _ = self._table(goal)
        if dist[start] < 0:
            raise ValueError(f"goal {self.layout.rc(goal)} is unreachable from {self.layout.rc(start)}")
        cells, actions = [int(start)], []
        while cells[-1] != goal:
            a = self.act(cells[-1], goal, rng)
            actions.append(a)
            cells.append(int(self._next[cells[-1], a]))
        return np.asarray(cells), np.asarray(actions, dtype=np.int64)
