"""The kitchen downstream task: the 30-d state and the ordered-reward semantics.

Subtasks are "completed" here by setting the simulator's joint positions of their elements to
the goal (a test-only shortcut: the scripted expert drives env.step only)."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import nbdi.envs  # noqa: F401
from nbdi.data.kitchen_state import state30
from nbdi.envs.kitchen import KitchenTaskEnv


@pytest.fixture(scope="module")
def env():
    e = KitchenTaskEnv()
    yield e
    e.close()


def _complete(env, task):
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES

    model, data = env.sim
    data.qpos[OBS_ELEMENT_INDICES[task]] = OBS_ELEMENT_GOALS[task]
    data.qvel[:] = 0
    mujoco.mj_forward(model, data)


def test_state30_slices_robot_and_object_positions(env):
    obs, info = env.reset(seed=0)
    model, data = env.sim
    assert obs.shape == (30,) and obs.dtype == np.float32
    # the 30-d state is qpos (with the env's small observation noise)
    np.testing.assert_allclose(obs, data.qpos, atol=0.01)
    np.testing.assert_array_equal(state30(info["observation59"]), obs)
    with pytest.raises(ValueError, match="expected 59 values"):
        state30(np.zeros(30))


def test_ordered_reward(env):
    env.reset(seed=0)
    zero = np.zeros(9)
    _, r, term, _, info = env.step(zero)
    assert r == 0 and info["completed_tasks"] == [] and not term
    _complete(env, "light switch")  # out of turn: does not count yet
    _, r, _, _, info = env.step(zero)
    assert r == 0 and "light switch" in info["tasks_done"] and info["completed_tasks"] == []
    _complete(env, "microwave")
    _, r, _, _, info = env.step(zero)
    assert r == 1 and info["completed_tasks"] == ["microwave"]
    _, r, _, _, _ = env.step(zero)
    assert r == 0  # counted once
    _complete(env, "kettle")
    _complete(env, "bottom burner")
    # kettle and bottom burner count now, and the light switch done earlier counts in its turn
    _, r, term, _, info = env.step(zero)
    assert r == 3 and info["completed_tasks"] == ["microwave", "kettle", "bottom burner", "light switch"]
    assert term


def test_registered_and_time_limit():
    e = gym.make("nbdi/KitchenMKBL-v0", max_episode_steps=5)
    e.reset(seed=1)
    for _ in range(5):
        _, _, term, trunc, _ = e.step(np.zeros(9))
    assert trunc and not term
    e.close()
    with pytest.raises(ValueError, match="kitchen tasks"):
        KitchenTaskEnv(tasks=["microwave", "toaster"])
