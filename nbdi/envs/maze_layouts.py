"""Maze layouts for PointMaze navigation: random training mazes and the fixed downstream mazes.

A layout is a :class:`nbdi.envs.grid_maze.Layout` (text: ``#`` wall, ``.`` free), one character
per MuJoCo cell (1 x 1 units). Training mazes follow SPiRL's task-agnostic set-up in spirit: an
open ``size x size`` room inside a wall border, partitioned by straight walls of random
orientation and length (30-50 % of the side), each with a one-cell door, placed where they
overlap existing walls least, until a quarter of the cells are walls. A wall is only kept if
the free space stays connected, so every start can reach every goal.

The downstream mazes (30x30 and 40x40) are generated the same way from fixed seeds, with a
fixed start and goal far apart: their shortest path is at least 60 % of the longest shortest
path in that maze. The 20x20 downstream maze (``maze20``, an unseen maze of the training mazes'
size: ``nbdi demo``'s task) has a fixed near goal instead, 9 moves from the start round a wall,
that a small budget can solve: the demo's skill priors alone reach it in 25-41 % of 500-step
episodes, uniform random actions in none of 48.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .grid_maze import Layout

# never a training seed (those are derived by hashing, nbdi.seeding.derive_seed)
DOWNSTREAM_SEEDS = {20: 20_000, 30: 30_000, 40: 40_000}
MIN_FAR_FRACTION = 0.6
FIXED_GOALS = {20: (7, 4)}  # (row, col); the demo's maze: a goal near enough for a 10-minute budget


def random_walls_layout(size: int = 20, seed: int = 0, *, coverage: float = 0.25,
                        min_len_frac: float = 0.3, max_len_frac: float = 0.5,
                        candidates: int = 8, max_attempts: int = 2000) -> Layout:
    """A ``(size + 2) x (size + 2)`` layout (``size x size`` inside a wall border)."""
    if size < 5:
        raise ValueError(f"maze size must be >= 5, got {size}")
    rng = np.random.default_rng(seed)
    walls = np.zeros((size, size), dtype=bool)
    attempts = 0
    while walls.mean() < coverage and attempts < max_attempts:
        attempts += 1
        best, best_overlap = None, None
        for _ in range(candidates):
            vertical = bool(rng.random() < 0.5)
            length = max(3, int(rng.uniform(min_len_frac, max_len_frac) * size))
            r0 = int(rng.integers(0, size - (length if vertical else 1) + 1))
            c0 = int(rng.integers(0, size - (1 if vertical else length) + 1))
            door = int(rng.integers(1, length - 1))
            seg = np.zeros_like(walls)
            if vertical:
                seg[r0:r0 + length, c0] = True
                seg[r0 + door, c0] = False
            else:
                seg[r0, c0:c0 + length] = True
                seg[r0, c0 + door] = False
            # overlap: existing walls within one cell of the new segment
            near = _dilate(seg)
            overlap = int((near & walls).sum())
            if best is None or overlap < best_overlap:
                best, best_overlap = seg, overlap
        trial = walls | best
        if _connected(~trial):
            walls = trial
    grid = np.ones((size + 2, size + 2), dtype=bool)
    grid[1:-1, 1:-1] = walls
    return Layout(tuple("".join("#" if w else "." for w in row) for row in grid))


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


def _connected(free: np.ndarray) -> bool:
    """Is the free space 4-connected? (flood fill by repeated dilation)"""
    if not free.any():
        return False
    seen = np.zeros_like(free)
    seen.flat[int(np.flatnonzero(free)[0])] = True
    while True:
        grown = _dilate(seen) & free
        if (grown == seen).all():
            return bool((seen == free).all())
        seen = grown


def all_pairs_distances(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Shortest-path lengths (moves) between all free cells: ``(cells (F,), dist (F, F))``,
    ``-1`` where unreachable. Breadth-first from every cell at once, one level per iteration."""
    cells = layout.free_cells
    index = -np.ones(layout.shape[0] * layout.shape[1], dtype=np.int64)
    index[cells] = np.arange(len(cells))
    nxt = index[layout.next_cells()[cells]]  # (F, 4) neighbour index (self where blocked)
    f = len(cells)
    dist = np.full((f, f), -1, dtype=np.int32)
    frontier = np.eye(f, dtype=bool)
    dist[frontier] = 0
    reached = frontier.copy()
    level = 0
    while frontier.any():
        level += 1
        new = np.zeros_like(frontier)
        for m in range(4):
            # cell j is reached from i at this level if some neighbour of j was on i's frontier
            new |= frontier[:, nxt[:, m]]
        new &= ~reached
        dist[new] = level
        reached |= new
        frontier = new
    return cells, dist


@dataclass(frozen=True)
class DownstreamMaze:
    name: str
    layout: Layout
    start: tuple[int, int]  # (row, col)
    goal: tuple[int, int]
    path_length: int  # shortest path, in cell moves
    diameter: int  # longest shortest path in the maze


@lru_cache(maxsize=None)
def downstream_maze(size: int) -> DownstreamMaze:
    """The fixed downstream maze of a given size (20, 30 or 40): generated from a fixed seed; start
    in the free cell nearest the top-left corner, goal the cell whose path distance from it is
    closest to (and at least) 60 % of the maze's diameter (size 20: the cell of ``FIXED_GOALS``)."""
    if size not in DOWNSTREAM_SEEDS:
        raise ValueError(f"downstream mazes exist for sizes {sorted(DOWNSTREAM_SEEDS)}, not {size}")
    layout = random_walls_layout(size, DOWNSTREAM_SEEDS[size])
    cells, dist = all_pairs_distances(layout)
    diameter = int(dist.max())
    rows, cols = np.divmod(cells, layout.shape[1])
    start_i = int(np.argmin(rows + cols))
    d = dist[start_i]
    far = np.flatnonzero(d >= int(np.ceil(MIN_FAR_FRACTION * diameter)))
    if size in FIXED_GOALS:
        r, c = FIXED_GOALS[size]
        goal_i = int(np.flatnonzero(cells == r * layout.shape[1] + c)[0])
    elif len(far) == 0:  # the corner is too central: use the diameter's end points
        start_i, goal_i = np.unravel_index(int(np.argmax(dist)), dist.shape)
    else:
        goal_i = int(far[np.argmin(d[far])])
    return DownstreamMaze(f"maze{size}", layout, layout.rc(int(cells[start_i])),
                          layout.rc(int(cells[goal_i])), int(dist[start_i, goal_i]), diameter)


def training_maze(seed: int, size: int = 20) -> Layout:
    return random_walls_layout(size, seed)


def resolve_maze(spec: str) -> tuple[Layout, DownstreamMaze | None]:
    """``train:SEED`` (a 20x20 training maze), ``maze20``, ``maze30`` or ``maze40``."""
    if spec in ("maze20", "maze30", "maze40"):
        m = downstream_maze(int(spec[4:]))
        return m.layout, m
    if spec.startswith("train:"):
        try:
            return training_maze(int(spec.split(":", 1)[1])), None
        except ValueError:
            pass
    raise ValueError(f"unknown maze '{spec}': use train:SEED, maze20, maze30 or maze40")
