"""Environments, registered with Gymnasium on import of ``nbdi.envs``.

One module per environment family; each adds its ids to ``ENV_IDS`` below.
"""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = {
    # id: (entry point, default kwargs)
    "nbdi/GridMaze-v0": ("nbdi.envs.grid_maze:GridMazeEnv", {}),
    # downstream PointMaze tasks: fixed unseen mazes, fixed far-apart start and goal, 2,000 steps
    # (Maze20: the demo's task, a 20x20 maze with its goal 9 moves away round a wall, 500 steps)
    "nbdi/Maze20-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "maze20", "max_episode_steps": 500}),
    "nbdi/Maze30-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "maze30"}),
    "nbdi/Maze40-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "maze40"}),
    # a 20x20 training maze (pass maze="train:SEED"), random start and goal
    "nbdi/MazeRandom-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "train:0"}),
    # Franka kitchen: microwave -> kettle -> bottom burner -> light switch, ordered, 280 steps
    "nbdi/KitchenMKBL-v0": ("nbdi.envs.kitchen:KitchenTaskEnv", {}),
    # block stacking: 5 random blocks (the data's scenes); the downstream row of 11, 1,000 steps
    "nbdi/StackingData-v0": ("nbdi.envs.stacking:StackingEnv", {"n_blocks": 5, "layout": "random"}),
    "nbdi/StackingSparse-v0": ("nbdi.envs.stacking:StackingEnv",
                               {"n_blocks": 11, "layout": "row", "table_half": 1.2, "max_episode_steps": 1000,
                                "random_gripper": False}),
}


def register_all() -> None:
    for env_id, (entry_point, kwargs) in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, kwargs=kwargs)


register_all()
