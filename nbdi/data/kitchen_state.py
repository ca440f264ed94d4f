"""The paper's 30-d Franka kitchen state (robot joint positions 9 + object positions 21), from
the kitchen observation layouts users have: FrankaKitchen-v1 / Minari (59-d), D4RL (60-d)."""

from __future__ import annotations

import numpy as np

ROBOT_QPOS = slice(0, 9)  # in the 59-d observation: robot qpos 9, robot qvel 9, object qpos 21, object qvel 20
OBJECT_QPOS = slice(18, 39)


def state30(observation59: np.ndarray) -> np.ndarray:
    """Robot joint positions + object positions from the 59-d observation (any leading shape)."""
    obs = np.asarray(observation59)
    if obs.shape[-1] != 59:
        raise ValueError(f"kitchen observation: expected 59 values in the last dimension, found {obs.shape[-1]}")
    return np.concatenate([obs[..., ROBOT_QPOS], obs[..., OBJECT_QPOS]], axis=-1).astype(np.float32)


def kitchen_state30(observations: np.ndarray) -> np.ndarray:
    """The 30-d state from a kitchen observation in any of the layouts users have:

    * 30 values: already the state;
    * 59 values: gymnasium-robotics FrankaKitchen-v1 / Minari ``D4RL/kitchen/*`` (the dict
      observation's ``observation`` entry): robot qpos 9, robot qvel 9, object qpos 21, object qvel 20;
    * 60 values: D4RL's kitchen HDF5 files (relay-policy-learning's ``kitchen_multitask_v0``):
      robot qpos 9, object qpos 21, then the 30-d goal.
    """
    obs = np.asarray(observations)
    d = obs.shape[-1] if obs.ndim else 0
    if d == 30:
        return obs.astype(np.float32)
    if d == 59:
        return state30(obs)
    if d == 60:
        return obs[..., :30].astype(np.float32)
    raise ValueError(f"kitchen observation: expected 30, 59 (FrankaKitchen-v1 / Minari) or 60 (D4RL) values "
                     f"in the last dimension, found {d} (shape {obs.shape})")
