"""``nbdi maze``: pictures and facts of the PointMaze layouts.

``render`` draws a maze (walls, start, goal) with, optionally, the trajectories of a dataset
recorded in it, and a montage of agent-centred views along one trajectory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io import json_line

if TYPE_CHECKING:
    from ..data.dataset import TrajectoryDataset


def mazes_in_data(ds: TrajectoryDataset) -> dict[str, int]:
    """The mazes a dataset's episodes were recorded in (``train:SEED``, ``maze30``...), in order of
    first appearance, with their episode counts."""
    counts: dict[str, int] = {}
    for m in ds.metadata:
        spec = f"train:{m['layout_seed']}" if m.get("layout_seed") is not None else m.get("maze")
        if spec is not None:
            counts[spec] = counts.get(spec, 0) + 1
    return counts


def _episodes_in_maze(ds, spec: str) -> list[int]:
    if spec.startswith("train:"):
        seed = int(spec.split(":", 1)[1])
        return [e for e, m in enumerate(ds.metadata) if m.get("layout_seed") == seed]
    return [e for e, m in enumerate(ds.metadata) if m.get("maze") == spec]


def expert_rollout(spec: str, seed: int = 0, max_steps: int = 2000) -> tuple[np.ndarray, np.ndarray, tuple[int, int],
                   tuple[int, int], bool]:
    """States and views of one expert episode in the maze (start/goal fixed or random)."""
    from ..collect.maze_expert import MazeExpert
    from ..envs.point_maze import PointMazeNavEnv

    env = PointMazeNavEnv(spec, view="raster", frame_stack=1, max_episode_steps=max_steps,
                          max_goal_distance=None if spec.startswith("maze") else 20)
    obs, info = env.reset(seed=seed)
    expert = MazeExpert(env.layout)
    expert.reset(env.goal_xy, env.goal_rc)
    states, views = [obs["state"]], [obs["view"]]
    start, goal = info["start_cell"], info["goal_cell"]
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(expert.act(obs["state"]))
        states.append(obs["state"])
        views.append(obs["view"])
        if term or trunc:
            break
    env.close()
    return np.asarray(states), np.asarray(views), start, goal, bool(info["success"])


def render_maze(spec: str | None, out: str | Path, data: str | None = None, max_episodes: int = 50,
                seed: int = 0) -> dict:
    """Draw maze ``spec`` (default with ``data``: the maze of its first episode) and the data's
    trajectories in it, or an expert rollout."""
    ds = None
    if data is not None:
        from ..data import DatasetError, load_dataset

        ds = load_dataset(data)
        found = mazes_in_data(ds)
        if spec is None:
            if not found:
                raise DatasetError("no episode carries a maze in its metadata ('layout_seed' or 'maze'); "
                                   "pass --maze", path=data)
            spec = next(iter(found))
        elif not _episodes_in_maze(ds, spec):
            listed = ", ".join(f"{k} ({n} episodes)" for k, n in list(found.items())[:8])
            more = f" and {len(found) - 8} more" if len(found) > 8 else ""
            raise DatasetError(f"no episode recorded in maze '{spec}'; this file's mazes: "
                               f"{listed or 'none'}{more}", path=data)
    elif spec is None:
        raise ValueError("maze render: pass --maze (train:SEED, maze30 or maze40) or --data")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..envs.maze_layouts import resolve_maze
    from ..envs.maze_view import xy_to_uv
    from ..io import atomic_path

    layout, downstream = resolve_maze(spec)
    h, w = layout.shape
    trajectories, views = [], None
    start = goal = None
    if downstream is not None:
        start, goal = downstream.start, downstream.goal
    if ds is not None:
        eps = _episodes_in_maze(ds, spec)
        for e in eps[:max_episodes]:
            ep = ds.episode(e, ["observations"])
            trajectories.append(xy_to_uv(ep["observations"][:, :2], layout))
        first = ds.episode(eps[0], ["images"]) if "images" in ds else None
        if first is not None:
            views = first["images"]
        meta = ds.metadata[eps[0]]
        if start is None and meta.get("start_cell") is not None:
            start, goal = tuple(meta["start_cell"]), tuple(meta["goal_cell"])
        ds.close()
    else:
        states, views, s, g, _ = expert_rollout(spec, seed)
        trajectories.append(xy_to_uv(states[:, :2], layout))
        start, goal = start or s, goal or g
    fig, ax = plt.subplots(figsize=(6, 6 * h / w))
    ax.imshow(~layout.free, cmap="Greys", extent=(0, w, h, 0), interpolation="nearest")
    cmap = plt.get_cmap("viridis")
    for i, uv in enumerate(trajectories):
        ax.plot(uv[:, 0], uv[:, 1], lw=0.8, alpha=0.7, color=cmap(i / max(1, len(trajectories) - 1)))
    if start is not None:
        ax.plot(start[1] + 0.5, start[0] + 0.5, "o", color="tab:green", ms=9, label="start")
    if goal is not None:
        ax.plot(goal[1] + 0.5, goal[0] + 0.5, "*", color="tab:red", ms=14, label="goal")
    title = spec if downstream is None else (f"{spec}: shortest path {downstream.path_length} moves "
                                             f"({downstream.path_length / downstream.diameter:.0%} of the diameter)")
    ax.set_title(title + (f", {len(trajectories)} trajectories" if data else ""), fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    if start is not None:
        ax.legend(loc="lower right", fontsize=7)
    out = Path(out)
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    plt.close(fig)
    montage_path = None
    if views is not None and len(views):
        idx = np.linspace(0, len(views) - 1, 16).astype(int)
        frames = views[idx][..., :3]
        grid = np.concatenate([np.concatenate(list(frames[r * 8:(r + 1) * 8]), axis=1) for r in range(2)], axis=0)
        montage_path = out.with_name(out.stem + "_views.png")
        fig, ax = plt.subplots(figsize=(8, 2.2))
        ax.imshow(grid, interpolation="nearest")
        ax.set_title(f"agent-centred views along one trajectory (steps {idx[0]}..{idx[-1]})", fontsize=8)
        ax.axis("off")
        with atomic_path(montage_path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
        plt.close(fig)
    return {"maze": spec, "png": str(out), "views_png": str(montage_path) if montage_path else None,
            "trajectories": len(trajectories)}


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_group

    gsub = add_group(sub, "maze", help="PointMaze layouts: render them, print their facts",
                     description="The PointMaze layouts: 20x20 training mazes (train:SEED) and the "
                                 "downstream mazes maze30 and maze40.")
    p = gsub.add_parser("render", help="draw a maze, its start and goal, and trajectories",
                        description="Draw the maze (walls black), start and goal, and either the "
                                    "trajectories of a dataset recorded in it (--data) or one expert "
                                    "rollout; also writes OUT_views.png, a montage of agent views.")
    p.add_argument("--maze", help="train:SEED, maze30 or maze40 (default with --data: the maze of its first "
                   "episode; an unknown one lists the file's mazes)")
    p.add_argument("--out", required=True, metavar="PNG")
    p.add_argument("--data", metavar="PATH", help="dataset whose episodes in this maze are drawn")
    p.add_argument("--episodes", type=int, default=50, help="at most this many trajectories (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the expert rollout without --data")
    p.set_defaults(func=cmd_render)
    p = gsub.add_parser("info", help="print a maze's size, start, goal, path length and diameter",
                        description="Print a maze's facts: size, start and goal cells, shortest path, "
                                    "diameter (longest shortest path), free cells.")
    p.add_argument("--maze", required=True, help="train:SEED, maze30 or maze40")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)


def maze_info(spec: str) -> dict:
    from ..envs.maze_layouts import all_pairs_distances, resolve_maze

    layout, downstream = resolve_maze(spec)
    _, dist = all_pairs_distances(layout)
    info = {"maze": spec, "rows": layout.shape[0], "cols": layout.shape[1],
            "free_cells": int(layout.free.sum()), "diameter": int(dist.max())}
    if downstream is not None:
        info.update(start=list(downstream.start), goal=list(downstream.goal),
                    path_length=downstream.path_length,
                    path_fraction_of_diameter=downstream.path_length / downstream.diameter)
    return info


def cmd_info(args: argparse.Namespace) -> int:
    info = maze_info(args.maze)
    if args.json:
        print(json_line(info))
    else:
        for k, v in info.items():
            print(f"{k}: {v}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    result = render_maze(args.maze, args.out, args.data, args.episodes, args.seed)
    views = f" and {result['views_png']}" if result["views_png"] else ""
    print(f"maze {result['maze']}: wrote {result['png']}{views}", file=sys.stderr)
    return 0
