"""What each method's starting policy does on the downstream task before any update: the skill
prior (skill methods: SAC's policy starts as a copy of it), the offline policy (bc-sac, iql-sac)
or a fresh actor (flat SAC), evaluated as `nbdi rl` evaluates, with the grid's own settings.

(``nbdi study baselines --only maze-readings`` and ``--only kitchen-zero-shot`` write
docs/results/baselines_*_zero_shot.md.)

``overrides`` change the config's values, as `nbdi pipeline --set` does (the kitchen's: the methods and
seeds).

The cells are the success rate where the environment reports one (the maze), else the return
(the kitchen: subtasks solved).

For every rl stage of the pipeline config whose inputs exist (skills, offline policy, novelty
labels), runs `nbdi --threads 1 rl` with the stage's own arguments and config section, a budget of
one lock-step of the environments (no update) and EPISODES evaluation episodes (default 32), into
OUT_zero_shot/ (OUT: the config's out; a run that exists is reused). The seeds differ in their
evaluation episodes and sampling noise only: the starting policy is the same for every seed.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import yaml

from ....config import load_config
from ....io import write_text_atomic
from ....methods import METHODS
from ....runs import metric_float, read_metrics
from ...pipeline import PipelineConfig, plan
from ...report import ci_cell


def zero_shot_runs(cfg: PipelineConfig, episodes: int, nbdi: str) -> dict[str, list[dict]]:
    """``{method: [last metrics row of each seed, ...]}`` for the rl stages whose inputs exist."""
    stages = plan(cfg)
    by_name = {st.name: st for st in stages}
    home = Path(f"{cfg.out}_zero_shot")
    found: dict[str, list[dict]] = {}
    for st in stages:
        if not st.short.startswith("rl_"):
            continue
        if not all(p.exists() for d in st.deps for p in by_name[d].outputs):
            continue
        argv = list(st.argv)
        method = argv[argv.index("--method") + 1]
        run = home / Path(argv[argv.index("--out") + 1]).name
        argv[argv.index("--out") + 1] = str(run)
        if not (run / "metrics.csv").exists() or not read_metrics(run):
            config = dict(st.config or {})
            envs = int(config.get("envs", 8))
            config.update(steps=envs, learning_starts=envs + 1, eval_episodes=episodes, checkpoint_interval=0)
            path = home / "configs" / f"{run.name}.yaml"
            write_text_atomic(path, yaml.safe_dump(config, sort_keys=False))
            print(f"zero-shot {run.name}", file=sys.stderr)
            subprocess.run([nbdi, "--threads", "1", *argv, "--config", str(path), "--overwrite"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        found.setdefault(method, []).append(read_metrics(run)[-1])
    return found


def main(config: Path, episodes: int = 32, overrides: list[str] = (), out: str | None = None) -> None:
    """Print the page for the pipeline ``config`` (``overrides`` as ``--set`` values; ``out``: its
    folder, if not the config's)."""
    nbdi = str(Path(sys.executable).with_name("nbdi"))
    cfg = load_config(PipelineConfig, config, list(overrides) + ([f"out={out}"] if out else []))
    found = zero_shot_runs(cfg, episodes, nbdi)
    env = cfg.envs[0]
    # the maze reports success, the kitchen only its return (subtasks solved)
    success = not any(math.isnan(metric_float(r.get("eval_success"))) for runs in found.values() for r in runs)
    key, cell = ("success", "success rate") if success else ("return", "return")
    print(f"## The starting policies on {env}, before any update\n")
    quoted = "".join(f" '{o}'" for o in overrides)
    print(f"`nbdi study baselines` ({Path(config).name}, {episodes} episodes{quoted}): each method's policy at 0 "
          "env steps "
          f"(skill methods: their skill prior; bc-sac / iql-sac: the offline policy; flat SAC: a fresh actor), "
          f"{episodes} evaluation episodes per seed. Cells: {cell}, mean +- 95 % CI over the seeds "
          f"(Student t), and {'the goals reached' if success else 'the subtasks solved'} of all episodes.\n")
    print(f"| method | seeds | mean choice | sampled | {'goals reached' if success else 'subtasks solved'} "
          "(mean choice / sampled) |")
    print("|---|---|---|---|---|")
    for m, runs in found.items():
        mean = [float(r[f"eval_{key}"]) for r in runs]
        sampled = [float(r[f"eval_sample_{key}"]) for r in runs]
        n = episodes * len(runs)
        print(f"| {METHODS[m].label} | {len(runs)} | {ci_cell(mean)} | {ci_cell(sampled)} | "
              f"{round(sum(mean) * episodes)} / {round(sum(sampled) * episodes)} of {n} |")

