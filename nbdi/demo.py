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
from typing import TYPE_CHECKING

from .io import json_line

if TYPE_CHECKING:
    from .experiments.pipeline import PipelineConfig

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


def pictures_and_probes(cfg: PipelineConfig, out: Path, probe_episodes: int = 32) -> dict:
    """What a newcomer reads after the pipeline: where the novelty module puts decision points
    (pictures of the novelty over the data's maze cells and positions, and its extremes), and each
    skill prior alone in closed loop on the downstream maze, before any RL (`nbdi skills probe`).
    Finished parts are reused."""
    import json

    from .analysis.novelty_pictures import novelty_figures
    from .analysis.skill_probe import ProbeConfig, probe_skills
    from .data import load_dataset
    from .novelty.train import NoveltyModel

    pictures = out / "pictures"
    if not (pictures / "maze_cells.png").exists():
        novelty_figures(NoveltyModel.load(out / "novelty"), load_dataset(out / "data.h5"), pictures)
    probes = {}
    for method in ("nbdi", "spirl"):
        folder = out / f"probe_{method}"
        if not (folder / "probe.json").exists():
            probe_skills(ProbeConfig(skills=str(out / f"skills_{method}"), env=cfg.envs[0],
                                     env_kwargs=dict(cfg.rl.get("env_kwargs", {})), episodes=probe_episodes),
                         folder, progress=False)
        probes[method] = json.loads((folder / "probe.json").read_text())
    # the NBDI probe carries its labelled data's statistics (decision-point share, skills shorter than H)
    labels = probes["nbdi"].get("labelled_data", {})
    return {"pictures": sorted(str(p) for p in pictures.glob("*.png")), "labels": labels, "probes": probes}


def _summary_text(found: dict, env: str) -> str:
    labels, probes = found["labels"], found["probes"]
    lines = ["", "What the demo found:"]
    if labels:
        lines.append(f"  decision points: {100 * labels.get('decision_point_fraction', float('nan')):.1f} % of the "
                     f"demonstrations' transitions (novelty above its 97th percentile); "
                     f"{100 * labels.get('skills_shorter_than_H', float('nan')):.0f} % of NBDI's training skills end "
                     f"at a decision point before H steps")
    for method, name in (("nbdi", "NBDI"), ("spirl", "SPiRL")):
        pr = probes[method]
        lines.append(f"  {name} prior alone on {env} ({pr['episodes']} episodes, before RL): goal reached in "
                     f"{100 * pr['success']:.0f} % of episodes; executed skills {pr['skill_len_mean']:.1f} steps on "
                     f"average ({100 * pr['skill_frac_short']:.0f} % shorter than H)")
    lines.append("  pictures: " + ", ".join(found["pictures"]))
    lines += ["",
              "A working run: maze_cells.png lights up the junctions and dead ends of the training maze",
              "(where the expert's next move is hard to predict) rather than the corridors; NBDI's skills",
              "end before H at such places while SPiRL's always run H steps. At a demo's budget the priors",
              "and agents seldom reach the far goal; docs/results/maze.md has them at the paper's budget."]
    return "\n".join(lines)


def cmd_demo(args: argparse.Namespace) -> int:
    from .config import apply_override, from_dict
    from .experiments.pipeline import PipelineConfig, run_pipeline

    cfg = from_dict(PipelineConfig, {**DEMO_CONFIG, "out": str(Path(args.out)), "seeds": [args.seed]})
    for o in args.overrides:
        cfg = apply_override(cfg, o)
    summary = run_pipeline(cfg, echo=lambda m: print(m, file=sys.stderr))
    found = pictures_and_probes(cfg, Path(cfg.out))
    print(_summary_text(found, cfg.envs[0]))
    rep = summary.get("report", {})
    print("\nResults (success rate of the deterministic policy at the end; a demo budget):")
    print(rep.get("results", "(no rl runs)"))
    print("Executed skill lengths:")
    print(rep.get("skill_lengths", ""))
    print(f"run folders, curves and logs in {args.out}/ ({summary['seconds']:.0f} s)", file=sys.stderr)
    print(json_line({"out": summary["out"], "seconds": summary["seconds"], "pictures": found["pictures"],
                     "prior_success": {m: p["success"] for m, p in found["probes"].items()}}))
    return 0
