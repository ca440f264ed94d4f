"""Many :class:`~nbdi.envs.point_maze.PointMazeNavEnv` of one maze stepped together, with the
views of all of them rasterised in one batched call.

Stepping E environments one by one spends most of its time outside the physics: the wrapper
layers, one view rasterisation, frame stacking, distance checks and info dicts per environment
and step. Here each point mass gets only what gymnasium-robotics' ``PointEnv.step`` does to its
simulator (velocity clipped to +-5, control set, ``mj_step``), straight on its ``MjData``, and
views, stacking, success and time limits are computed once for the whole batch. Two calls are
left out because they do not change the state: the ``mj_forward`` inside ``set_state`` (the
step's own forward pass recomputes everything from qpos, qvel and the warm start) and the
``mj_rnePostConstraint`` after it (contact forces for sensors). Results are identical to
stepping the environments themselves (tested, through wall contacts, successes, time limits and
resets); resets go through each environment's own ``reset``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import mujoco
import numpy as np

from .maze_view import xy_to_uv
from .point_maze import PointMazeNavEnv

if TYPE_CHECKING:
    import gymnasium as gym


# wrappers that gym.make adds and whose effect the batched step reproduces
_ALLOWED_WRAPPERS = ("OrderEnforcing", "PassiveEnvChecker", "TimeLimit")


def _time_limit(env) -> float:
    """The tightest TimeLimit in ``env``'s wrapper chain (inf without), or None if some other
    wrapper is present (its effect would be skipped)."""
    import gymnasium as gym

    limit = np.inf
    while isinstance(env, gym.Wrapper):
        name = type(env).__name__
        if name not in _ALLOWED_WRAPPERS:
            return None
        if name == "TimeLimit":
            limit = min(limit, env._max_episode_steps)
        env = env.env
    return limit


def batchable(envs: Sequence[gym.Env]) -> bool:
    """All raster-view PointMazeNavEnv on the same layout (one renderer serves them all), with
    no wrappers but those of ``gym.make``."""
    if any(_time_limit(e) is None for e in envs):
        return False
    raw = [getattr(e, "unwrapped", e) for e in envs]
    if not all(isinstance(r, PointMazeNavEnv) and r.view_kind == "raster" for r in raw):
        return False
    first = raw[0]
    return all(r.layout.rows == first.layout.rows and r.frame_stack == first.frame_stack
               and r.renderer.size == first.renderer.size and r.renderer.fov == first.renderer.fov for r in raw)


class PointMazeStepper:
    """The batched step of E maze environments (``envs``: the Gymnasium objects)."""

    def __init__(self, envs: Sequence[gym.Env]):
        self.raw: list[PointMazeNavEnv] = [e.unwrapped for e in envs]
        first = self.raw[0]
        self.layout, self.renderer, self.k = first.layout, first.renderer, first.frame_stack
        n, s = len(self.raw), first.renderer.size
        if self.k > 8:
            raise ValueError(f"the batched maze stepper stacks at most 8 frames (one bit each), got {self.k}")
        # each environment's last k frames as one stack index (MazeViewRenderer.stack_index)
        self.index = np.zeros((n, s, s), np.uint8)
        # a TimeLimit wrapper (gym.make(..., max_episode_steps=N)) truncates like the env's own limit
        self.limits = np.array([min(env.max_episode_steps, _time_limit(e)) for env, e in zip(self.raw, envs)])
        # each point mass's simulator (gymnasium-robotics PointMazeEnv.point_env), and views of
        # its qpos, qvel and ctrl: MjData's arrays keep their memory for the data's lifetime, and
        # fetching them anew is an attribute lookup and a new array view, several per environment
        # and step
        self.sims = [(env._pm.point_env.model, env._pm.point_env.data, env._pm.point_env.frame_skip)
                     for env in self.raw]
        self.qpos = [data.qpos for _, data, _ in self.sims]
        self.qvel = [data.qvel for _, data, _ in self.sims]
        self.ctrl = [data.ctrl for _, data, _ in self.sims]
        self.radius = np.array([env.success_distance for env in self.raw])
        self.own_limits = np.array([env.max_episode_steps for env in self.raw])
        self.goals = np.array([env.goal_xy for env in self.raw], dtype=np.float64)

    def sync(self, i: int, view: np.ndarray) -> None:
        """Take environment ``i``'s stacked view and goal after its own ``reset``."""
        self.index[i] = self.renderer.stack_index(
            [self.renderer.codes_of(view[..., 3 * j:3 * j + 3]) for j in range(self.k)])
        self.goals[i] = self.raw[i].goal_xy

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
             list[dict]]:
        # = np.clip, without its argument handling
        actions = np.minimum(np.maximum(np.asarray(actions, np.float64), -1.0), 1.0)
        rows = []
        # per environment in Python floats: NumPy scalars, row views and slice assignments cost
        # more than the arithmetic of a point mass (2-d qpos, qvel and ctrl)
        for (model, data, frame_skip), qpos, qvel, ctrl, (a0, a1) in zip(
                self.sims, self.qpos, self.qvel, self.ctrl, actions.tolist()):
            v0, v1 = qvel.tolist()  # PointEnv._clip_velocity (a no-op inside +-5)
            if v0 > 5.0 or v0 < -5.0 or v1 > 5.0 or v1 < -5.0:
                qvel[0], qvel[1] = min(max(v0, -5.0), 5.0), min(max(v1, -5.0), 5.0)
            ctrl[0], ctrl[1] = a0, a1
            mujoco.mj_step(model, data, nstep=frame_skip)
            rows.append(qpos.tolist() + qvel.tolist())
        state = np.array(rows, np.float32)
        for env in self.raw:
            env._t += 1
        t = np.array([env._t for env in self.raw])
        # the same float64 distance as PointMazeNavEnv.step (from the float32 state)
        xy = state[:, :2].astype(np.float64)
        d = xy - self.goals
        success = np.sqrt(np.add.reduce(d * d, axis=1)) <= self.radius  # np.linalg.norm's own sum
        # the env's own limit truncates only unsuccessful steps; a TimeLimit wrapper truncates
        # regardless (gymnasium sets both flags then)
        truncated = (~success & (t >= self.own_limits)) | (t >= self.limits)
        # drop the oldest frame, add the new one
        codes = self.renderer.codes(xy_to_uv(xy, self.layout))
        self.index = self.renderer.push(self.index, codes, self.k)
        views = self.renderer.views_of(self.index, self.k)
        infos = [{"success": s} for s in success.tolist()]
        return state, views, success.astype(np.float64), success, truncated, infos
