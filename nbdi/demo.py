"""``nbdi demo``: the README's main job — a small maze pipeline end to end on built-in parts.

Collect expert demonstrations on random 20x20 PointMazes, fit the novelty module, label decision
points, fit NBDI and SPiRL skill models, train NBDI, SPiRL and flat SAC agents on the unseen
downstream maze, and print the results table and the skill-length table. Nothing is downloaded.
The budget is small (about 10 minutes on 2 cores): the table shows that the whole pipeline runs,
not the paper's numbers; `docs/results/` has the real experiment and its command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .io import json_line

DEMO_CONFIG = {
    "collect": {"episodes": 300, "episodes_per_maze": 10},
    "novelty": {"steps": 2000, "eval_every": 250, "state_novelty_steps": 500},
    "skills": {"epochs": 4, "steps_per_epoch": 100, "val_segments": 512},
    "envs": ["nbdi/Maze30-v0"],
    "rl": {"steps": 24_000, "envs": 8, "learning_starts": 2_000, "log_interval": 4_000, "eval_interval": 8_000,
           "eval_episodes": 4, "checkpoint_interval": 8_000},
    "rl_sac": {"updates_per_choice": 0.125},  # one update per lock-step of 8 environments
    "methods": ["nbdi", "spirl", "sac"],
    "seeds": [0],
    "parallel": 2,
}


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run a small maze pipeline end to end on built-in data",
                       description="Run NBDI end to end on built-in parts (no downloads): collect maze "
                                   "demonstrations, novelty, decision points, NBDI and SPiRL skills, then "
                                   "NBDI / SPiRL / flat SAC on the unseen 30x30 maze; prints the results "
                                   "table. About 10 minutes on 2 cores. Re-running reuses finished stages.")
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)")
    p.add_argument("--seed", type=int, default=0, help="seed of the agents (data and skills use 0)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a pipeline config value, e.g. --set rl.steps=48000")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from .config import apply_override, from_dict
    from .experiments.pipeline import PipelineConfig, run_pipeline

    cfg = from_dict(PipelineConfig, {**DEMO_CONFIG, "out": str(Path(args.out)), "seeds": [args.seed]})
    for o in args.overrides:
        cfg = apply_override(cfg, o)
    summary = run_pipeline(cfg, echo=lambda m: print(m, file=sys.stderr))
    rep = summary.get("report", {})
    print("\nResults (success rate of the deterministic policy at the end; a demo budget):")
    print(rep.get("results", "(no rl runs)"))
    print("Executed skill lengths:")
    print(rep.get("skill_lengths", ""))
    print(f"run folders, curves and logs in {args.out}/ ({summary['seconds']:.0f} s)", file=sys.stderr)
    print(json_line({"out": summary["out"], "seconds": summary["seconds"]}))
    return 0
