"""``nbdi collect``: write task-agnostic demonstration datasets with scripted experts."""

from __future__ import annotations

import argparse
import json
from typing import Callable

from ..io import json_line


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..cli_args import add_group

    gsub = add_group(sub, "collect", help="collect demonstration datasets with scripted experts",
                     description="Collect task-agnostic demonstrations with scripted experts into "
                                 "a native nbdi dataset.", metavar="ENV")
    p = gsub.add_parser(
        "maze", help="PointMaze demonstrations in random 20x20 mazes (planner + PD expert)",
        description="Run the planner expert (shortest path on the cell graph + waypoint PD control) on "
                    "gymnasium-robotics PointMaze in random 20x20 training mazes, random start and goal, "
                    "and write states, actions, 32x32 agent-centred views and per-episode metadata "
                    "(layout seed, start, goal, success) to a native dataset. Failed episodes are kept, "
                    "flagged and counted. A run folder PATH.collect/ holds the config, per-maze metrics "
                    "and the log.")
    _common_arguments(p, 1000)
    p.add_argument("--noise", type=float, help="std of Gaussian action noise (default 0)")
    p.set_defaults(func=cmd_collect_maze)

    p = gsub.add_parser(
        "kitchen", help="Franka kitchen demonstrations of 3-4 subtasks in varied orders (scripted expert)",
        description="Run the scripted Franka kitchen expert (inverse kinematics on the simulator, driving "
                    "only env.step) on FrankaKitchen-v1 through 3 or 4 of the 7 subtasks per episode, in "
                    "random orders that never form the downstream sequence (microwave, kettle, bottom "
                    "burner, light switch), with random speed, waypoint jitter and warm-up; optionally "
                    "(--set start_posture=0.15 --set action_noise=[0,0.15]) random start postures and noise "
                    "injected into the executed arm actions while the fingers are open (DART: the dataset "
                    "records the expert's action). "
                    "Writes the 30-d "
                    "state, the 59-d observation, actions, rewards and per-step subtask flags to a native "
                    "dataset; failed episodes are kept and flagged. A run folder PATH.collect/ holds the "
                    "config, per-episode metrics and the log. About 2.5 s per episode per worker "
                    "(the MuJoCo kitchen and the expert's inverse kinematics).")
    _common_arguments(p, 600)
    p.set_defaults(func=cmd_collect_kitchen)

    p = gsub.add_parser(
        "stacking", help="block-stacking demonstrations: one tower of 2-4 blocks per random 5-block scene",
        description="Run the scripted pick-and-place expert on nbdi/StackingData-v0 (5 blocks at random "
                    "positions, a gripper in the vertical plane): in each episode it builds one tower of a "
                    "random height (2-4 blocks) from blocks in a random order (approach, descend, grasp, lift, "
                    "carry, lower, release), with a random top speed, placement jitter and grip timing. Never "
                    "the downstream layout (11 blocks in a row). Writes the gripper's 5-d state, 32x32 views, "
                    "the blocks' poses, actions, the stack height as reward and the expert's phase per step to "
                    "a native dataset; failed towers are kept and flagged. A run folder PATH.collect/ holds "
                    "the config, per-episode metrics and the log. About 1,000 steps/s per worker.")
    _common_arguments(p, 1000)
    p.set_defaults(func=cmd_collect_stacking)


def _common_arguments(p: argparse.ArgumentParser, default_episodes: int) -> None:
    from ..cli_args import add_config_arguments

    p.add_argument("--episodes", type=int, help=f"number of episodes (default {default_episodes})")
    p.add_argument("--out", required=True, metavar="PATH", help="output dataset (.h5)")
    p.add_argument("--seed", type=int)
    p.add_argument("--workers", type=int, help="parallel processes (default 1)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    _write_flags(p)
    add_config_arguments(p)


def _write_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help="keep PATH if its collection finished; else collect it again from the first episode "
                        "(a collection is deterministic per seed)")
    g.add_argument("--overwrite", "--force", dest="overwrite", action="store_true",
                   help="replace PATH and its run folder if they exist (--force: the same)")


def _finished(out: str) -> dict | None:
    """The summary of a finished collection at ``out`` (its run folder's summary.json), or None."""
    from pathlib import Path

    summary = Path(out).with_suffix(".collect") / "summary.json"
    if Path(out).is_file() and summary.is_file():
        return json.loads(summary.read_text())
    return None


def _check_output(args: argparse.Namespace) -> dict | None:
    """None: collect (into a fresh or replaced output); a summary: --resume keeps a finished one."""
    from pathlib import Path

    from ..data.errors import DatasetError

    if args.resume:
        return _finished(args.out)
    if Path(args.out).exists() and not args.overwrite:
        raise DatasetError("output exists; pass --overwrite to replace it or --resume to keep it", path=args.out)
    return None


def _collect(args: argparse.Namespace, cfg_cls: type, collect: Callable, keys: tuple[str, ...],
             detail: Callable[[dict], str] = lambda summary: "") -> int:
    """One collect command: the config from the flags, the collection (or, with --resume, the
    finished one kept), and its summary: one JSON line, or one sentence with ``detail`` in it."""
    from ..cli_args import config_from_args

    cfg = config_from_args(cfg_cls, args, {k: k for k in keys})
    summary = _check_output(args) or collect(cfg, args.out, overwrite=args.overwrite or args.resume)
    if args.json:
        print(json_line(summary))
    else:
        print(f"wrote {summary['path']}: {summary['episodes']} episodes, {summary['transitions']} transitions, "
              f"success rate {summary['success_rate']:.3f} ({summary['failures']} failures){detail(summary)}, "
              f"{summary['transitions_per_second']:.0f} transitions/s, {summary['bytes'] / 1e6:.1f} MB")
    return 0


def cmd_collect_maze(args: argparse.Namespace) -> int:
    from .maze import MazeCollectConfig, collect_maze

    return _collect(args, MazeCollectConfig, collect_maze, ("episodes", "seed", "workers", "noise"))


def cmd_collect_kitchen(args: argparse.Namespace) -> int:
    from .kitchen import KitchenCollectConfig, collect_kitchen

    def per_subtask(summary: dict) -> str:
        return "; per subtask: " + ", ".join(f"{t} {v:.2f}" for t, v in summary["subtask_success"].items()
                                            if v is not None)

    return _collect(args, KitchenCollectConfig, collect_kitchen, ("episodes", "seed", "workers"), per_subtask)


def cmd_collect_stacking(args: argparse.Namespace) -> int:
    from .stacking import StackingCollectConfig, collect_stacking

    def per_height(summary: dict) -> str:
        return "; towers of " + ", ".join(f"{h} blocks {v:.3f}" for h, v in summary["success_by_height"].items()
                                          if v is not None)

    return _collect(args, StackingCollectConfig, collect_stacking, ("episodes", "seed", "workers"), per_height)
