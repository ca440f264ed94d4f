"""Environments, registered with Gymnasium on import of ``nbdi.envs``.

One module per environment family; each adds its ids to ``ENV_IDS`` below.
"""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = {
    "nbdi/GridMaze-v0": "nbdi.envs.grid_maze:GridMazeEnv",
}


def register_all() -> None:
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point)


register_all()
