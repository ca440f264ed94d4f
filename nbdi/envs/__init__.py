"""Environments, registered with Gymnasium on import of ``nbdi.envs``.

One module per environment family; each adds its ids to ``ENV_IDS`` below, with the family whose
values (``nbdi.defaults.FAMILIES``: the skill model's KL weight, skill SAC's target divergence,
what SAC's critic reads) its stages take. ``env_family`` and ``dataset_family`` read that
registered metadata, never an id's spelling.
"""

from __future__ import annotations

from typing import Optional

import gymnasium as gym

from ..defaults import FAMILIES

ENV_IDS = {
    # id: (entry point, default kwargs, family)
    "nbdi/GridMaze-v0": ("nbdi.envs.grid_maze:GridMazeEnv", {}, "maze"),
    # downstream PointMaze tasks: fixed unseen mazes, fixed far-apart start and goal, 2,000 steps
    # (Maze20: the demo's task, a 20x20 maze with its goal 9 moves away round a wall, 500 steps)
    "nbdi/Maze20-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "maze20", "max_episode_steps": 500}, "maze"),
    "nbdi/Maze30-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "maze30"}, "maze"),
    "nbdi/Maze40-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "maze40"}, "maze"),
    # a 20x20 training maze (pass maze="train:SEED"), random start and goal
    "nbdi/MazeRandom-v0": ("nbdi.envs.point_maze:PointMazeNavEnv", {"maze": "train:0"}, "maze"),
    # Franka kitchen: microwave -> kettle -> bottom burner -> light switch, ordered, 280 steps
    "nbdi/KitchenMKBL-v0": ("nbdi.envs.kitchen:KitchenTaskEnv", {}, "kitchen"),
    # block stacking: 5 random blocks (the data's scenes); the downstream row of 11, 1,000 steps
    "nbdi/StackingData-v0": ("nbdi.envs.stacking:StackingEnv", {"n_blocks": 5, "layout": "random"}, "stacking"),
    "nbdi/StackingSparse-v0": ("nbdi.envs.stacking:StackingEnv",
                               {"n_blocks": 11, "layout": "row", "table_half": 1.2, "max_episode_steps": 1000,
                                "random_gripper": False}, "stacking"),
}
# environments of other packages whose data this project reads (Minari's D4RL kitchen datasets)
OTHER_ENV_FAMILIES = {"FrankaKitchen-v1": "kitchen"}
DEFAULT_FAMILY = "maze"  # the paper's values, for an environment of no registered family


def register_all() -> None:
    for env_id, (entry_point, kwargs, _) in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, kwargs=kwargs)


def registered_family(env_id: str) -> Optional[str]:
    """The family registered for ``env_id`` (this project's ids, and ``OTHER_ENV_FAMILIES``), else None."""
    if env_id in ENV_IDS:
        return ENV_IDS[env_id][2]
    return OTHER_ENV_FAMILIES.get(env_id)


def env_family(env_id: str) -> str:
    """The family of a Gymnasium id: its registered one, else ``DEFAULT_FAMILY`` (the paper's values)."""
    return registered_family(env_id) or DEFAULT_FAMILY


def sac_reads_views(env_id: str) -> bool:
    """Whether SAC's critic (and flat SAC's own policy) read the views by default on ``env_id``: its
    registered family's choice (``FAMILIES``); the views on an environment of no registered family,
    whose state need not determine its reward."""
    family = registered_family(env_id)
    return FAMILIES[family].sac_views if family is not None else True


def dataset_family(attrs: dict, has_images: bool) -> tuple[str, str]:
    """The family of a dataset, for the presets of the stages that learn from it, and how it was
    found: that registered for the environment it was collected on (``attrs["env"]``, which
    ``nbdi collect`` writes), else by its spaces as SPiRL's presets go: ``maze`` (its image preset)
    for data with views, ``kitchen`` (its state preset) for state-only data."""
    env = str(attrs.get("env") or "")
    family = registered_family(env)
    if family is not None:
        return family, f"registered for {env}"
    how = "views" if has_images else "state only"
    return ("maze" if has_images else "kitchen"), f"from the data's spaces ({how}; no registered env)"


register_all()
