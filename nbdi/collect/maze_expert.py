"""The maze expert: a shortest path on the cell graph, followed by a waypoint PD controller on the
point mass.

Each step the expert finds the agent's cell, and targets the centre of the next cell on a
shortest path to the goal cell (the neighbour one move closer; ties broken towards the
neighbour in the direction the agent already moves, so it does not zig-zag through open
rooms), or the goal itself once in the goal cell. The action is a PD law
``clip(kp * (target - position) - kd * velocity, -1, 1)`` plus optional Gaussian noise
(the paper's sub-optimal-data study). Because every target lies in a 4-neighbour cell and walls
are whole cells, the straight line to it never crosses a wall.
"""

from __future__ import annotations

import numpy as np

from ..envs.grid_maze import MOVES, Layout
from ..envs.maze_view import xy_to_uv


class MazeExpert:
    def __init__(self, layout: Layout, *, kp: float = 10.0, kd: float = 0.8, noise: float = 0.0,
                 lookahead: int = 2):
        self.layout, self.kp, self.kd, self.noise = layout, kp, kd, float(noise)
        self.lookahead = int(lookahead)
        self._next = layout.next_cells()
        self._w = layout.shape[1]
        self._dist: np.ndarray | None = None
        self.goal_xy = np.zeros(2)
        self.goal_uv = np.zeros(2)
        self.goal_cell = 0

    def reset(self, goal_xy: np.ndarray, goal_cell: tuple[int, int]) -> None:
        self.goal_xy = np.asarray(goal_xy, dtype=np.float64)
        self.goal_uv = xy_to_uv(self.goal_xy, self.layout)
        self.goal_cell = goal_cell[0] * self._w + goal_cell[1]
        self._dist = self.layout.distances_to(self.goal_cell)

    def waypoint_uv(self, uv: np.ndarray, vel_uv: np.ndarray) -> np.ndarray:
        """The point (cell coordinates) the controller steers to from position ``uv``."""
        r, c = int(np.floor(uv[1])), int(np.floor(uv[0]))
        cell = r * self._w + c
        if cell == self.goal_cell or self._dist[cell] < 0:
            return self.goal_uv
        path = [cell]
        for _ in range(self.lookahead):
            cur = path[-1]
            if cur == self.goal_cell:
                break
            nbrs = self._next[cur]
            closer = [m for m in range(4) if nbrs[m] != cur and self._dist[nbrs[m]] == self._dist[cur] - 1]
            if len(path) == 1 and len(closer) > 1:
                # prefer the move along the current velocity
                closer.sort(key=lambda m: -(MOVES[m][1] * vel_uv[0] + MOVES[m][0] * vel_uv[1]))
            path.append(int(nbrs[closer[0]]))
        nxt = path[1]
        if nxt == self.goal_cell:
            return self.goal_uv
        # look one cell further when it is straight ahead: no braking at every cell centre
        target = np.array([nxt % self._w + 0.5, nxt // self._w + 0.5])
        if len(path) > 2:
            step1 = np.array(divmod(nxt, self._w)) - np.array(divmod(cell, self._w))
            step2 = np.array(divmod(path[2], self._w)) - np.array(divmod(nxt, self._w))
            if (step1 == step2).all():
                target = np.array([path[2] % self._w + 0.5, path[2] // self._w + 0.5])
        return target

    def act(self, state: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        xy, vel = state[:2], state[2:4]
        uv = xy_to_uv(xy, self.layout)
        vel_uv = np.array([vel[0], -vel[1]])
        target_uv = self.waypoint_uv(uv, vel_uv)
        err_uv = target_uv - uv
        err_xy = np.array([err_uv[0], -err_uv[1]])
        action = self.kp * err_xy - self.kd * vel
        if self.noise > 0:
            action = action + (rng or np.random.default_rng()).normal(0.0, self.noise, 2)
        return np.clip(action, -1.0, 1.0).astype(np.float32)
