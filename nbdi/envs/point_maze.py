"""PointMaze navigation: gymnasium-robotics' PointMaze (a real MuJoCo point mass) on nbdi's maze
layouts, with an agent-centred top-down view.

Observation (a ``Dict``):

- ``state``: ``(x, y, vx, vy)`` float32, in gymnasium-robotics coordinates (1 unit per cell,
  origin at the map centre, y up);
- ``view``: ``(size, size, 3 * frame_stack)`` uint8, the agent-centred views of the last
  ``frame_stack`` steps stacked on channels (oldest first); rasterised by
  :class:`~nbdi.envs.maze_view.MazeViewRenderer` by default, or rendered by MuJoCo with
  ``view="mujoco"`` (a top-down camera tracking the agent; needs ``MUJOCO_GL=egl`` or
  ``osmesa`` on a headless machine), or absent with ``view="none"``.

Reward 1 when the agent is within ``success_distance`` of the goal (gymnasium-robotics' 0.45 by
default; SPiRL used 2.0), which ends the episode; ``max_episode_steps`` (2,000) truncates it.
``info["success"]``, ``info["cell"]`` and ``info["goal_cell"]`` are always set.

Starts and goals: fixed for the downstream mazes; otherwise a uniformly random free start and a
random goal among the free cells between ``min_goal_distance`` and ``max_goal_distance`` moves
away on the cell graph. ``reset(options={"start_cell": (r, c), "goal_cell": (r, c)})``
overrides both. As in gymnasium-robotics, both positions get uniform noise of +-0.25 cells.
"""

from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np

from .grid_maze import Layout
from .maze_layouts import DownstreamMaze, resolve_maze
from .maze_view import MazeViewRenderer, xy_to_uv
from .robotics import import_robotics


def _point_maze_class():
    return import_robotics("gymnasium_robotics.envs.maze.point_maze").PointMazeEnv


class PointMazeNavEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, maze: str | Layout = "train:0", *, start_cell: Optional[tuple[int, int]] = None,
                 goal_cell: Optional[tuple[int, int]] = None, max_episode_steps: int = 2000,
                 success_distance: float = 0.45, view: str = "raster", view_size: int = 32,
                 fov_cells: float = 5.0, frame_stack: int = 2, min_goal_distance: int = 1,
                 max_goal_distance: Optional[int] = None, position_noise: float = 0.25,
                 render_mode: Optional[str] = None):
        if isinstance(maze, Layout):
            layout, downstream = maze, None
            self.maze_name = "custom"
        else:
            layout, downstream = resolve_maze(maze)
            self.maze_name = maze
        self.layout: Layout = layout
        self.downstream: DownstreamMaze | None = downstream
        if downstream is not None:
            start_cell = start_cell or downstream.start
            goal_cell = goal_cell or downstream.goal
        self.fixed_start, self.fixed_goal = start_cell, goal_cell
        for name, cell in (("start_cell", start_cell), ("goal_cell", goal_cell)):
            if cell is not None and not layout.free[tuple(cell)]:
                raise ValueError(f"{name} {tuple(cell)} is a wall")
        if view not in ("raster", "mujoco", "none"):
            raise ValueError(f"view must be raster, mujoco or none, got '{view}'")
        self.view_kind, self.frame_stack = view, int(frame_stack)
        self.max_episode_steps = int(max_episode_steps)
        self.success_distance = float(success_distance)
        self.min_goal_distance, self.max_goal_distance = int(min_goal_distance), max_goal_distance
        self.render_mode = render_mode
        maze_map = [[1 if ch == "#" else 0 for ch in row] for row in layout.rows]
        kwargs = {}
        if view == "mujoco" or render_mode == "rgb_array":
            kwargs = dict(render_mode="rgb_array", width=view_size if view == "mujoco" else 480,
                          height=view_size if view == "mujoco" else 480)
        self._pm = _point_maze_class()(maze_map=maze_map, continuing_task=False, **kwargs)
        self._pm.position_noise_range = float(position_noise)  # not a constructor argument there
        if view == "mujoco":
            self._setup_tracking_camera(fov_cells)
        self.renderer = MazeViewRenderer(layout, view_size, fov_cells) if view == "raster" else None
        spaces = {"state": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)}
        if view != "none":
            spaces["view"] = gym.spaces.Box(0, 255, (view_size, view_size, 3 * self.frame_stack), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._frames: list[np.ndarray] = []
        self._t = 0
        self.goal_xy = np.zeros(2)
        self.goal_rc = (0, 0)
        self._dist_cache: dict[tuple[int, int], np.ndarray] = {}

    # ------------------------------------------------------------------ helpers
    def _setup_tracking_camera(self, fov_cells: float) -> None:
        import mujoco

        renderer = self._pm.point_env.mujoco_renderer
        body = self._pm.point_env.model.body("particle").id
        renderer.default_cam_config = {"type": mujoco.mjtCamera.mjCAMERA_TRACKING, "trackbodyid": body,
                                       "distance": fov_cells * 1.2, "elevation": -90.0, "azimuth": 90.0}

    def cell_of(self, xy: np.ndarray) -> tuple[int, int]:
        u, v = xy_to_uv(xy, self.layout)
        return int(np.floor(v)), int(np.floor(u))

    def distances_from(self, cell: tuple[int, int]) -> np.ndarray:
        if cell not in self._dist_cache:
            self._dist_cache[cell] = self.layout.distances_to(cell[0] * self.layout.shape[1] + cell[1])
        return self._dist_cache[cell]

    def _view(self, xy: np.ndarray) -> np.ndarray:
        if self.view_kind == "raster":
            return self.renderer.render(xy_to_uv(xy, self.layout))
        return np.ascontiguousarray(self._pm.render())

    def _obs(self, raw: np.ndarray) -> dict:
        obs = {"state": raw.astype(np.float32)}
        if self.view_kind != "none":
            self._frames.append(self._view(raw[:2]))
            del self._frames[:-self.frame_stack]
            while len(self._frames) < self.frame_stack:
                self._frames.insert(0, self._frames[0])
            obs["view"] = np.concatenate(self._frames, axis=-1)
        return obs

    def _pick_cells(self, options: dict) -> tuple[tuple[int, int], tuple[int, int]]:
        rng = self.np_random
        free = self.layout.free_cells
        w = self.layout.shape[1]
        start = options.get("start_cell", self.fixed_start)
        if start is None:
            start = divmod(int(free[rng.integers(len(free))]), w)
        start = (int(start[0]), int(start[1]))
        goal = options.get("goal_cell", self.fixed_goal)
        if goal is None:
            d = self.distances_from(start)[free]
            ok = (d >= max(1, self.min_goal_distance))
            if self.max_goal_distance is not None:
                ok &= d <= self.max_goal_distance
            if not ok.any():
                raise ValueError(f"no goal cell between {self.min_goal_distance} and "
                                 f"{self.max_goal_distance} moves from {start}")
            cand = free[ok]
            goal = divmod(int(cand[rng.integers(len(cand))]), w)
        return start, (int(goal[0]), int(goal[1]))

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        start, goal = self._pick_cells(dict(options or {}))
        inner_seed = int(self.np_random.integers(2**31))
        raw, _ = self._pm.reset(seed=inner_seed, options={"reset_cell": np.array(start),
                                                          "goal_cell": np.array(goal)})
        self.goal_xy = np.asarray(self._pm.goal, dtype=np.float64).copy()
        self.goal_rc = goal
        self._t = 0
        self._frames = []
        state = raw["observation"]
        success = bool(np.linalg.norm(state[:2] - self.goal_xy) <= self.success_distance)
        # return_bound: the largest episode return (reward 1 at the goal, where the episode ends); no
        # value of a state can exceed it (nbdi rl logs its critic's largest Q against it)
        info = {"success": success, "cell": self.cell_of(state[:2]), "goal_cell": goal, "start_cell": start,
                "goal": self.goal_xy.copy(), "return_bound": 1.0}
        return self._obs(state), info

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        raw, _, _, _, _ = self._pm.step(action)
        self._t += 1
        state = raw["observation"]
        success = bool(np.linalg.norm(state[:2] - self.goal_xy) <= self.success_distance)
        truncated = (not success) and self._t >= self.max_episode_steps
        info = {"success": success, "cell": self.cell_of(state[:2]), "goal_cell": self.goal_rc,
                "goal": self.goal_xy.copy()}
        return self._obs(state), float(success), success, truncated, info

    def render(self) -> Optional[np.ndarray]:
        return self._pm.render()

    def close(self) -> None:
        self._pm.close()
