"""``nbdi demo``: the README's main job — a small maze pipeline end to end on built-in parts.

Collect expert demonstrations on random 20x20 PointMazes, fit the novelty module, label decision
points, fit NBDI and SPiRL skill models, train NBDI, SPiRL and flat SAC agents (20k env steps) on
``nbdi/Maze20-v0`` (an unseen 20x20 maze, goal 9 moves away round a wall, 500-step episodes,
reward only at the goal), and print what a newcomer reads: where the decision points fall (pictures), how
often each skill prior alone reaches the goal, how often each agent reached it while training and
in its evaluations, the results table and the skill-length table. Nothing is downloaded. The
budget is small (under 10 minutes on 2 cores): it shows skills against flat SAC on a small
task, not the paper's numbers; `docs/results/` has the real experiment and its command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .io import json_line

if TYPE_CHECKING:
    from .experiments.pipeline import PipelineConfig

DEMO_ENV = "nbdi/Maze20-v0"
DEMO_CONFIG = {
    "collect": {"episodes": 300, "episodes_per_maze": 10, "workers": 2, "compression": "gzip"},  # 9 MB, not 23
    "novelty": {"steps": 1200, "eval_every": 200, "state_novelty_steps": 400},
    "skills": {"epochs": 3, "steps_per_epoch": 100, "val_segments": 512},
    "envs": [DEMO_ENV],
    # batch 128 (the paper's 256 halves the agents' speed here): a demo's budget, the same for every method
    "rl": {"steps": 20_000, "envs": 8, "learning_starts": 2_000, "log_interval": 2_000, "eval_interval": 5_000,
           "eval_episodes": 8, "checkpoint_interval": 10_000, "sac": {"batch_size": 128}},
    "rl_sac": {"updates_per_choice": 0.125},  # one update per lock-step of 8 environments
    "methods": ["nbdi", "spirl", "sac"],
    "seeds": [0],
    "seed_scope": "rl",  # more seeds are more agents on the same skill models: a demo's minutes
    "parallel": 2,
}


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run a small maze pipeline end to end on built-in data",
                       description="Run NBDI end to end on built-in parts (no downloads): collect maze "
                                   "demonstrations, novelty, decision points, NBDI and SPiRL skills, then "
                                   "NBDI / SPiRL / flat SAC (20k env steps each) on nbdi/Maze20-v0, an "
                                   "unseen 20x20 maze; prints what it found (pictures, the priors alone, the "
                                   "agents' goals reached) and the results table. Under 10 minutes on 2 cores. "
                                   "Re-running reuses finished stages.")
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)")
    p.add_argument("--seeds", type=int, nargs="+", default=DEMO_CONFIG["seeds"], metavar="SEED",
                   help="seeds of the agents (default 0; each more seed adds about 4 minutes; "
                        "data and skills use 0)")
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
    from .experiments.pipeline import skills_name
    from .methods import get_method
    from .novelty.train import NoveltyModel

    pictures = out / "pictures"
    if not (pictures / "maze_cells.png").exists():
        novelty_figures(NoveltyModel.load(out / "novelty"), load_dataset(out / "data.h5"), pictures)
    probes = {}
    for method in ("nbdi", "spirl"):
        folder = out / f"probe_{method}"
        if not (folder / "probe.json").exists():
            skills = out / skills_name(get_method(method), cfg, cfg.seeds[0])  # the first seed's fit
            probe_skills(ProbeConfig(skills=str(skills), env=cfg.envs[0],
                                     env_kwargs=dict(cfg.rl.get("env_kwargs", {})), episodes=probe_episodes),
                         folder, progress=False)
        probes[method] = json.loads((folder / "probe.json").read_text())
    # the NBDI probe carries its labelled data's statistics (decision-point share, skills shorter than H)
    labels = probes["nbdi"].get("labelled_data", {})
    return {"pictures": sorted(str(p) for p in pictures.glob("*.png")), "labels": labels, "probes": probes}


def goals_reached(out: Path, envs: list[str]) -> dict[str, dict]:
    """Per method, over its seeds' rl runs in ``out/rl``: training episodes that reached the goal
    (of those finished), and the evaluations' success (deterministic and sampled policy) over the
    second half of training. Training episodes are the steadier count at a demo's budget: a run
    finishes tens of them, an evaluation 8."""
    import math

    from .experiments.pipeline import env_slug
    from .experiments.report import METHOD_ORDER
    from .runs import metric_float, read_metrics

    found: dict[str, dict] = {}
    for method in METHOD_ORDER:
        reached = finished = 0
        evals: dict[str, list[float]] = {"eval_success": [], "eval_sample_success": []}
        runs = sorted(p for env in envs for p in (out / "rl").glob(f"{method}_{env_slug(env)}_s*")
                      if (p / "metrics.csv").exists())
        for run in runs:
            rows = read_metrics(run)
            last_episodes, steps = 0, max(metric_float(r["env_steps"]) for r in rows)
            for r in rows:
                new, success = int(metric_float(r["episodes"])) - last_episodes, metric_float(r["success"])
                last_episodes += new
                if new and math.isfinite(success):
                    reached += round(success * new)
                    finished += new
                if metric_float(r["env_steps"]) > steps / 2:
                    for key, values in evals.items():
                        v = metric_float(r.get(key))  # a flat or older run may lack the sampled column
                        if math.isfinite(v):
                            values.append(v)
        if runs:
            found[method] = {"seeds": len(runs), "train_reached": reached, "train_episodes": finished,
                             **{k: (sum(v) / len(v) if v else math.nan) for k, v in evals.items()}}
    return found


def _summary_text(found: dict, env: str) -> str:
    from .experiments.report import METHOD_NAMES

    labels, probes = found["labels"], found["probes"]
    lines = ["", "What the demo found:"]
    if labels:
        lines.append(f"  decision points: {100 * labels.get('decision_point_fraction', float('nan')):.1f} % of the "
                     f"demonstrations' transitions (novelty above its 97th percentile); "
                     f"{100 * labels.get('skills_shorter_than_H', float('nan')):.0f} % of NBDI's training skills end "
                     f"at a decision point before H steps")
    for method in ("nbdi", "spirl"):
        pr = probes[method]
        lines.append(f"  {METHOD_NAMES[method]} prior alone on {env} ({pr['episodes']} episodes, before RL): "
                     f"goal reached in {100 * pr['success']:.0f} % of episodes; executed skills "
                     f"{pr['skill_len_mean']:.1f} steps on average "
                     f"({100 * pr['skill_frac_short']:.0f} % shorter than H)")
    for method, g in found.get("agents", {}).items():
        seeds = f"{g['seeds']} seed" + "s" * (g["seeds"] != 1)
        lines.append(f"  {METHOD_NAMES[method]} agent on {env} ({seeds}): goal reached in "
                     f"{g['train_reached']} of {g['train_episodes']} training episodes; second-half evaluations "
                     f"{100 * g['eval_success']:.0f} % (deterministic), "
                     f"{100 * g['eval_sample_success']:.0f} % (sampled)")
    lines.append("  pictures: " + ", ".join(found["pictures"]))
    lines += ["",
              "A working run: maze_cells.png lights up the junctions and doors of the training maze (where",
              "the expert's next move is hard to predict) rather than the corridors. The flat SAC agent",
              "explores one action at a time and almost never reaches the goal in its 20k steps; the skill",
              "agents, which move skill by skill along the corridors, reach it in a share of their training",
              "episodes and evaluations. One seed at 20k steps does not tell NBDI from SPiRL, and NBDI's",
              "termination head is still young (its executed skills end before H far less often than its",
              "training skills do): telling them apart takes the budget of docs/results/maze/maze.md",
              "(commands there)."]
    return "\n".join(lines)


def cmd_demo(args: argparse.Namespace) -> int:
    from .config import apply_override, from_dict
    from .experiments.pipeline import PipelineConfig, run_pipeline

    cfg = from_dict(PipelineConfig, {**DEMO_CONFIG, "out": str(Path(args.out)), "seeds": list(args.seeds)})
    for o in args.overrides:
        cfg = apply_override(cfg, o)
    summary = run_pipeline(cfg, echo=lambda m: print(m, file=sys.stderr))
    found = pictures_and_probes(cfg, Path(cfg.out))
    found["agents"] = goals_reached(Path(cfg.out), cfg.envs)
    print(_summary_text(found, cfg.envs[0]))
    rep = summary.get("report", {})
    print("\nResults (success rate of the deterministic policy at the end; a demo budget):")
    print(rep.get("results", "(no rl runs)"))
    print("Executed skill lengths:")
    print(rep.get("skill_lengths", ""))
    print(f"run folders, curves and logs in {args.out}/ ({summary['seconds']:.0f} s)", file=sys.stderr)
    print(json_line({"out": summary["out"], "seconds": summary["seconds"], "pictures": found["pictures"],
                     "prior_success": {m: p["success"] for m, p in found["probes"].items()},
                     "agents": found["agents"]}))
    return 0
