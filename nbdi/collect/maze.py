"""``nbdi collect maze``: task-agnostic PointMaze demonstrations from the planner expert.

Episodes are grouped by maze: each group builds one random 20x20 training maze (its layout
seed is derived from ``--seed`` and the group index, and recorded per episode) and runs
``episodes_per_maze`` episodes in it, each from a random start to a random goal at most
``max_goal_distance`` cell moves away (so that the expert can reach it within the 500-step
limit, as in SPiRL's data). Groups run in parallel processes; results are written in group
order, so the dataset does not depend on the number of workers.

Each episode records ``observations`` (x, y, vx, vy), ``actions``, ``images`` (the 32x32
agent-centred view at each step; stack consecutive frames for the two-frame observation),
``rewards``, ``terminals``, ``truncations``, the final state and view, and metadata: layout
seed, start and goal cells, goal position, success and length. Failed episodes are kept,
flagged ``success: false``, and counted in the summary: nothing is hidden.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..config import require, require_ranges

# Local imports: the environment, its expert and the writer are imported inside the functions that
# collect. The pipeline and the command line read this module's MazeCollectConfig (its defaults and
# checks) to plan and validate a collect stage, and must not pay for importing PointMaze (MuJoCo,
# Gymnasium) to do so.


@dataclass
class MazeCollectConfig:
    episodes: int = 1000
    episodes_per_maze: int = 10  # a new random layout every this many episodes
    maze_size: int = 20  # training mazes: 20x20 cells inside a wall border (SPiRL)
    max_episode_steps: int = 500  # SPiRL's training episodes are at most 500 steps
    min_goal_distance: int = 3  # cell moves between start and goal
    max_goal_distance: int = 20
    noise: float = 0.0  # std of Gaussian action noise (sub-optimal data study)
    success_distance: float = 0.45  # gymnasium-robotics PointMaze
    view_size: int = 32
    fov_cells: float = 5.0
    seed: int = 0
    workers: int = 1
    # of the views: lzf (fast to decode when sampled from disk) or gzip (2.4x smaller on maze views;
    # the skill and novelty fits read the views into memory once)
    compression: str = "lzf"

    def __post_init__(self) -> None:
        require(self.compression in ("lzf", "gzip"), "compression", "lzf or gzip", self.compression)
        require_ranges(self, at_least_one=("episodes", "episodes_per_maze", "maze_size", "max_episode_steps",
                                           "min_goal_distance", "max_goal_distance", "view_size", "workers"),
                       positive_finite=("success_distance", "fov_cells"))
        require(self.noise >= 0 and self.noise < float("inf"), "noise", "a finite std >= 0", self.noise)


def _collect_group(args) -> list[tuple[dict, dict, dict]]:
    """Run one maze group; returns ``(steps, metadata, final)`` per episode."""
    cfg_dict, group, n_episodes = args
    cfg = MazeCollectConfig(**cfg_dict)
    from ..envs.maze_layouts import random_walls_layout
    from ..envs.maze_view import MazeViewRenderer, xy_to_uv
    from ..envs.point_maze import PointMazeNavEnv
    from ..seeding import derive_seed
    from .maze_expert import MazeExpert

    layout_seed = derive_seed(cfg.seed, "maze-layout", group)
    layout = random_walls_layout(cfg.maze_size, layout_seed)
    env = PointMazeNavEnv(layout, view="none", max_episode_steps=cfg.max_episode_steps,
                          success_distance=cfg.success_distance,
                          min_goal_distance=cfg.min_goal_distance, max_goal_distance=cfg.max_goal_distance)
    renderer = MazeViewRenderer(layout, cfg.view_size, cfg.fov_cells)
    expert = MazeExpert(layout, noise=cfg.noise)
    rng = np.random.default_rng(derive_seed(cfg.seed, "maze-expert", group))
    out = []
    for i in range(n_episodes):
        obs, info = env.reset(seed=derive_seed(cfg.seed, "maze-episode", group, i))
        start_cell = list(info["start_cell"])
        expert.reset(env.goal_xy, env.goal_rc)
        states, actions, rewards, terms, truncs = [obs["state"]], [], [], [], []
        while True:
            a = expert.act(obs["state"], rng)
            obs, r, term, trunc, info = env.step(a)
            actions.append(a)
            rewards.append(r)
            terms.append(term)
            truncs.append(trunc)
            states.append(obs["state"])
            if term or trunc:
                break
        states = np.asarray(states, dtype=np.float32)
        views = renderer.render(xy_to_uv(states[:, :2], layout))  # all frames in one batch
        steps = {"observations": states[:-1], "actions": np.asarray(actions, dtype=np.float32),
                 "images": views[:-1], "rewards": np.asarray(rewards, dtype=np.float32),
                 "terminals": np.asarray(terms, dtype=bool), "truncations": np.asarray(truncs, dtype=bool)}
        meta = {"layout_seed": int(layout_seed), "maze_group": int(group), "start_cell": start_cell,
                "goal_cell": list(env.goal_rc), "goal_xy": [float(v) for v in env.goal_xy],
                "success": bool(info["success"]), "length": len(actions)}
        out.append((steps, meta, {"observations": states[-1], "images": views[-1]}))
    env.close()
    return out


def collect_maze(cfg: MazeCollectConfig, path: str | os.PathLike, *, progress: bool = True,
                 run_dir: str | os.PathLike | None = None, overwrite: bool = False) -> dict:
    from ..data.native import NativeWriter
    from ..progress import progress_bar
    from ..runs import Run
    from . import finish_collection, ordered_map

    if cfg.episodes < 1 or cfg.episodes_per_maze < 1:
        raise ValueError("episodes and episodes_per_maze must be >= 1")
    groups = []
    left, g = cfg.episodes, 0
    while left > 0:
        n = min(cfg.episodes_per_maze, left)
        groups.append((asdict(cfg), g, n))
        left -= n
        g += 1
    path = Path(path)
    run_dir = Path(run_dir) if run_dir is not None else path.with_suffix(".collect")
    attrs = {"env": "nbdi/MazeRandom-v0", "generator": "nbdi collect maze", "config": asdict(cfg),
             "state": "x, y, vx, vy (gymnasium-robotics coordinates)",
             "images": f"{cfg.view_size}x{cfg.view_size} agent-centred view, {cfg.fov_cells} cells across; "
                       "stack 2 consecutive frames for the observation"}
    t0 = time.perf_counter()
    n_success = n_episodes = 0
    lengths = []
    with Run(run_dir, cfg, overwrite=overwrite, resume=False) as run:
        run.log(f"collecting {cfg.episodes} episodes in {len(groups)} mazes with {cfg.workers} worker(s) -> {path}")
        with ordered_map(_collect_group, groups, cfg.workers) as results, \
                NativeWriter(path, attrs=attrs, compression=cfg.compression) as writer:
            bar = progress_bar(total=cfg.episodes, desc="collecting maze", unit="ep", disable=not progress)
            for g_index, episodes in enumerate(results):
                g_success = 0
                for steps, meta, final in episodes:
                    writer.append(steps, meta, final)
                    n_episodes += 1
                    n_success += meta["success"]
                    g_success += meta["success"]
                    lengths.append(meta["length"])
                bar.update(len(episodes))
                bar.set_postfix(success=f"{n_success / n_episodes:.3f}")
                run.log_metrics({"maze_group": g_index, "layout_seed": episodes[0][1]["layout_seed"],
                                 "episodes": len(episodes), "successes": g_success,
                                 "mean_length": float(np.mean([m["length"] for _, m, _ in episodes])),
                                 "elapsed_s": time.perf_counter() - t0})
            bar.close()
        seconds = time.perf_counter() - t0
        return finish_collection(run, path, run_dir, lengths, n_success, seconds, {"mazes": len(groups)})
