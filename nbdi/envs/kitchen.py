"""The Franka kitchen downstream task on gymnasium-robotics' FrankaKitchen-v1 (real MuJoCo).

``KitchenTaskEnv(tasks=...)``: +1 for each subtask completed **in the given order**: a subtask
counts only once every earlier one has counted (D4RL / SPiRL's ``ENFORCE_TASK_ORDER``). In one
step several consecutive subtasks can count if all of them are within the threshold. A subtask
done early, out of turn, counts when its turn comes if it is still done then. Completion: the
task's elements within ``BONUS_THRESH`` (0.3) of their goal, on the simulator's true joint
positions (as gymnasium-robotics checks them). The episode terminates when all subtasks have
counted and is truncated after ``max_episode_steps`` (280, the paper's).

Observation: the paper's 30-d state (robot joint positions 9 + object positions 21), sliced from
the 59-d FrankaKitchen observation by :func:`nbdi.data.kitchen_state.state30`. ``info["completed_tasks"]`` lists the
subtasks counted so far (in order); ``info["tasks_done"]`` every subtask whose elements are at
their goal now, in any order.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np

from ..data.kitchen_state import state30
from .robotics import import_robotics

ALL_TASKS = ("microwave", "kettle", "light switch", "slide cabinet", "hinge cabinet", "bottom burner",
             "top burner")
DOWNSTREAM_TASKS = ("microwave", "kettle", "bottom burner", "light switch")  # the paper's MKBL


def _kitchen_module():
    return import_robotics("gymnasium_robotics.envs.franka_kitchen.kitchen_env")


class KitchenTaskEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(self, tasks: Sequence[str] = DOWNSTREAM_TASKS, *, max_episode_steps: int = 280,
                 render_mode: Optional[str] = None, width: int = 480, height: int = 480):
        km = _kitchen_module()
        self.tasks = tuple(tasks)
        unknown = [t for t in self.tasks if t not in km.OBS_ELEMENT_GOALS]
        if unknown or len(set(self.tasks)) != len(self.tasks) or not self.tasks:
            raise ValueError(f"kitchen tasks: expected distinct names from {list(km.OBS_ELEMENT_GOALS)}, "
                             f"got {list(self.tasks)}")
        self._indices, self._goals, self._thresh = km.OBS_ELEMENT_INDICES, km.OBS_ELEMENT_GOALS, km.BONUS_THRESH
        kwargs = {"render_mode": render_mode, "width": width, "height": height} if render_mode else {}
        # every task is tracked by the inner env; the ordered reward is ours
        self._env = km.KitchenEnv(tasks_to_complete=list(ALL_TASKS), terminate_on_tasks_completed=False,
                                  remove_task_when_completed=False, **kwargs)
        self.render_mode = render_mode
        self.max_episode_steps = int(max_episode_steps)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (30,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (9,), np.float32)
        self.completed: list[str] = []
        self._t = 0

    @property
    def controller_bounds(self) -> np.ndarray:
        """(9, 2) joint position limits that FrankaKitchen clips its servo targets to."""
        return np.asarray(self._env.robot_env.robot_pos_bound[:9], float).copy()

    @property
    def sim(self) -> tuple[Any, Any]:
        """The MuJoCo ``(model, data)`` of the kitchen (read them; write nothing while acting)."""
        return self._env.model, self._env.data

    def tasks_done(self) -> list[str]:
        """Every subtask whose elements are within the threshold of their goal now (true qpos)."""
        qpos = self._env.data.qpos
        return [t for t in ALL_TASKS if np.linalg.norm(qpos[self._indices[t]] - self._goals[t]) < self._thresh]

    def _info(self, done_now: list[str], obs59: np.ndarray) -> dict:
        return {"completed_tasks": list(self.completed), "tasks_done": done_now,
                "tasks_to_complete": [t for t in self.tasks if t not in self.completed],
                "observation59": obs59.copy()}

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        obs, _ = self._env.reset(seed=seed)
        self.completed, self._t = [], 0
        o59 = np.array(obs["observation"], copy=True)  # the env reuses its buffers
        # return_bound: the largest episode return (reward 1 per subtask, each once)
        return state30(o59), {**self._info(self.tasks_done(), o59), "return_bound": float(len(self.tasks))}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, _, _, _, _ = self._env.step(np.clip(np.asarray(action, np.float64), -1.0, 1.0))
        self._t += 1
        done_now = self.tasks_done()
        reward = 0.0
        for task in self.tasks[len(self.completed):]:  # in order; stop at the first not done
            if task not in done_now:
                break
            self.completed.append(task)
            reward += 1.0
        terminated = len(self.completed) == len(self.tasks)
        truncated = (not terminated) and self._t >= self.max_episode_steps
        o59 = np.array(obs["observation"], copy=True)
        return state30(o59), reward, terminated, truncated, self._info(done_now, o59)

    def render(self) -> Optional[np.ndarray]:
        return self._env.render()

    def close(self) -> None:
        self._env.close()
