"""NBDI (and SPiRL, the control) on the 40x40 maze, the RL code against the skill model
(docs/results/maze/maze_skill_draws.md):
``nbdi study baselines --only nbdi-draws`` (:func:`run`). docs/results/maze/maze.md's NBDI (code
3323ef1, its own skill model) reached the goal in 3 of 5 seeds; the baselines grid's NBDI (a skill
model fit on this machine from the same demonstrations) in none. Into OUT (runs/maze_nbdi_draws):

1. the rl code of commit 3323ef1 (a git worktree) on the grid's NBDI skill model, seeds 0 and 1
   (:func:`convert` makes a copy of the skill run that that code loads: its skill-model config has
   no termination-head options; the head on the decoder's trunk, ``shared``, was its only one);
2. two more draws of that skill model (seeds 1 and 2, the grid's data, labels and settings), each
   with today's NBDI agent, seed 0;
3. the control: the same two draws of SPiRL's skill model, each with today's SPiRL agent;
4. every skill model's prior before any update, 96 evaluation episodes;

then :func:`table`. Needs runs/maze_baselines (data, labels, both skill models). Each step is
skipped or resumed when done or started. About 5 hours of one core.

Per rl run: the training episodes that reached the goal (and the env steps of the first), the
evaluations over the second half (mean choice; sampled where the code evaluates both), the KL of
the policy to the prior at the end (without a reward it drifts off the prior as omega falls, one
step per update) and the executed skills' mean length.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import torch
import yaml

from ....checkpoints import load_checkpoint
from ....runs import metric_float, read_metrics
from ...study import REPO, StudyContext, printed

OLD_CODE = "3323ef1"  # the rl code of docs/results/maze/maze.md's NBDI runs
RL = {"steps": 300000, "envs": 8, "learning_starts": 5000, "log_interval": 5000, "eval_interval": 20000,
      "eval_episodes": 8, "checkpoint_interval": 20000, "threads": 1}

NEW_HEAD_KEYS = ("termination_head", "termination_hidden", "termination_layers")


def convert(src: Path, dst: Path) -> None:
    ck = load_checkpoint(src / "checkpoints" / "best.pt")
    cfg = dict(ck["model_cfg"])
    if cfg.get("termination_head", "shared") != "shared":
        raise ValueError(f"{src}: termination_head {cfg['termination_head']!r}; commit 3323ef1 has only 'shared'")
    ck["model_cfg"] = {k: v for k, v in cfg.items() if k not in NEW_HEAD_KEYS}
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "checkpoints").mkdir(parents=True)
    shutil.copy(src / "config.yaml", tmp / "config.yaml")
    torch.save(ck, tmp / "checkpoints" / "best.pt")
    tmp.rename(dst)


def run_row(run: Path) -> dict:
    rows = read_metrics(run)
    last_steps = metric_float(rows[-1]["env_steps"])
    goals, first, previous = 0, None, 0
    for r in rows:
        episodes = int(metric_float(r["episodes"]))
        new, previous = episodes - previous, episodes
        success = metric_float(r["success"])
        if new > 0 and math.isfinite(success) and success > 0:
            goals += round(success * new)
            first = first if first is not None else int(metric_float(r["env_steps"]))
    half = [r for r in rows if metric_float(r["env_steps"]) > last_steps / 2 and math.isfinite(
        metric_float(r.get("eval_success"))) and int(metric_float(r["env_steps"])) % 20000 == 0]

    def mean_of(key: str) -> float:
        values = [metric_float(r.get(key)) for r in half]
        values = [v for v in values if math.isfinite(v)]
        return sum(values) / len(values) if values else math.nan

    return {"steps": int(last_steps), "episodes": int(metric_float(rows[-1]["episodes"])), "goals": goals,
            "first": first, "eval": mean_of("eval_success"), "sampled": mean_of("eval_sample_success"),
            "divergence": metric_float(rows[-1]["divergence"]),
            "skill_length": metric_float(rows[-1]["skill_len_mean"])}


def fmt(v: float, spec: str = ".2f") -> str:
    return "-" if not math.isfinite(v) else f"{v:{spec}}"


ZERO_SHOT_NAMES = {"skills_grid": ("NBDI", "the grid's (seed 0)"), "skills_seed1": ("NBDI", "seed 1"),
                   "skills_seed2": ("NBDI", "seed 2"), "skills_spirl_grid": ("SPiRL", "the grid's (seed 0)"),
                   "skills_spirl_seed1": ("SPiRL", "seed 1"), "skills_spirl_seed2": ("SPiRL", "seed 2")}


def table(out: Path, grid_root: Path = Path("runs/maze_baselines")) -> None:
    """Print the page: the rl and zero-shot runs in ``out`` beside the grid's NBDI and SPiRL runs."""
    grid = grid_root / "rl"
    runs = [("NBDI", "the grid's (seed 0)", "current", grid / f"nbdi_maze40_v0_s{s}", s) for s in (0, 1, 2)]
    runs += [("NBDI", "the grid's (seed 0)", "3323ef1", out / f"rl_3323ef1_grid_skills_s{s}", s) for s in (0, 1)]
    for k in (1, 2):
        runs += [("NBDI", f"seed {k}", "current", out / f"rl_skills_seed{k}_s{s}", s) for s in (0, 1)]
    runs += [("SPiRL", "the grid's (seed 0)", "current", grid / f"spirl_maze40_v0_s{s}", s) for s in (0, 1, 2)]
    for k in (1, 2):
        runs += [("SPiRL", f"seed {k}", "current", out / f"rl_spirl_skills_seed{k}_s{s}", s) for s in (0, 1)]
    print("## NBDI and SPiRL on nbdi/Maze40-v0: the RL code against the skill model\n")
    print("`nbdi study baselines --only nbdi-draws` (into "
          f"{out}). Every run: 300k env steps, the settings of configs/maze_baselines.yaml's NBDI and SPiRL runs; "
          "the skill models fit on the grid's data (NBDI: and its NBDI labels) with configs/maze_baselines.yaml's "
          "skills_nbdi or skills_spirl settings, `--seed K`. Goals: training episodes that reached the goal (first "
          "at env step). Evaluations: mean over the second half's evaluations, 8 episodes each (the code of 3323ef1 "
          "evaluates the mean choice only). KL: the policy's divergence from the prior at the end (without a reward "
          "it drifts off the prior as omega falls, one step per update: NBDI ~12k updates, SPiRL ~29.5k).\n")
    print("| method | skill model | rl code | seed | episodes | goals (first at) | evaluation, mean choice | "
          "evaluation, sampled | KL at the end | executed skills, last 5k steps |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for method, skills, code, run, seed in runs:
        if not (run / "metrics.csv").is_file():
            continue
        r = run_row(run)
        first = f" ({r['first'] // 1000}k)" if r["first"] is not None else ""
        unfinished = "" if r["steps"] >= 300000 else f" (at {r['steps'] // 1000}k)"
        print(f"| {method} | {skills} | {code} | {seed}{unfinished} | {r['episodes']} | {r['goals']}{first} | "
              f"{fmt(r['eval'])} | {fmt(r['sampled'])} | {fmt(r['divergence'], '.3f')} | "
              f"{fmt(r['skill_length'], '.1f')} |")
    zero = [out / "zero_shot" / name / "metrics.csv" for name in ZERO_SHOT_NAMES]
    zero = [m for m in zero if m.is_file()]
    if zero:
        print("\n### The priors before any update\n")
        print("Each skill model's prior as the starting policy (`nbdi rl` at 0 updates), evaluation episodes "
              "as the table's: success with the mean choice and with sampled choices.\n")
        print("| method | skill model | episodes | mean choice | sampled |")
        print("|---|---|---|---|---|")
        for m in zero:
            last = read_metrics(m)[-1]
            n = int(yaml.safe_load((m.parent / "config.yaml").read_text())["eval_episodes"])
            mean, sampled = metric_float(last["eval_success"]), metric_float(last["eval_sample_success"])
            method, name = ZERO_SHOT_NAMES[m.parent.name]
            print(f"| {method} | {name} | {n} | {round(mean * n)} ({fmt(mean)}) | {round(sampled * n)} "
                  f"({fmt(sampled)}) |")


def _finished(run: Path, steps: int) -> bool:
    rows = read_metrics(run) if (run / "metrics.csv").exists() else []
    return bool(rows) and int(metric_float(rows[-1]["env_steps"])) >= steps


def _old_code_runs(ctx: StudyContext, grid: Path, out: Path, rl_yaml: Path) -> None:
    code = out / f"code_{OLD_CODE}"
    if not code.exists():
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(code.resolve()), OLD_CODE],
                       check=True)
    skills = out / f"skills_grid_for_{OLD_CODE}"
    if not skills.exists():
        convert(grid / "skills_nbdi", skills)
    for seed in (0, 1):
        run = out / f"rl_{OLD_CODE}_grid_skills_s{seed}"
        if _finished(run, RL["steps"]):  # its replay buffer is gone, so that code's --resume would fail
            continue
        cmd = [sys.executable, "-m", "nbdi", "rl", "--env", "nbdi/Maze40-v0", "--method", "nbdi", "--seed",
               str(seed), "--skills", str(skills), "--config", str(rl_yaml), "--out", str(run)]
        cmd += ["--resume"] if (run / "config.yaml").exists() else []
        ctx.echo(f"  (code {OLD_CODE}) nbdi {' '.join(cmd[3:])}")
        with open(out / "logs" / f"rl_{OLD_CODE}_s{seed}.log", "w") as log:
            subprocess.run(cmd, check=True, stdout=log, stderr=log, env={**os.environ, "PYTHONPATH": str(code)})
        for replay in (run / "checkpoints").glob("replay_*.npz"):
            replay.unlink()


def run(ctx: StudyContext, grid: Path, out: Path) -> str:
    """Steps 1-4 of this module's doc into ``out``, on the baselines grid in ``grid``; returns the page."""
    (out / "logs").mkdir(parents=True, exist_ok=True)
    rl_yaml = out / "rl.yaml"
    rl_yaml.write_text(yaml.safe_dump(RL, sort_keys=False))
    _old_code_runs(ctx, grid, out, rl_yaml)
    priors = {"skills_grid": (grid / "skills_nbdi", "nbdi"), "skills_spirl_grid": (grid / "skills_spirl", "spirl")}
    for mode, method in (("nbdi", "nbdi"), ("spirl", "spirl")):  # more draws of each skill model, today's agent
        for k in (1, 2):
            name = f"skills_seed{k}" if mode == "nbdi" else f"skills_spirl_seed{k}"
            ctx.nbdi("skills", "fit", "--data", grid / "data.h5", *(["--labels", grid / "novelty" / "labels.h5"]
                                                                    if mode == "nbdi" else []),
                     "--mode", mode, "--config", grid / "configs" / f"skills_{mode}.yaml", "--seed", k,
                     "--out", out / name, "--resume", log=out / "logs" / f"{name}.log")
            agent = f"rl_{name}_s0" if mode == "nbdi" else f"rl_spirl_skills_seed{k}_s0"
            ctx.nbdi("rl", "--env", "nbdi/Maze40-v0", "--method", method, "--seed", 0, "--skills", out / name,
                     "--config", rl_yaml, "--out", out / agent, "--resume", threads=None,
                     log=out / "logs" / f"{agent}.log")
            priors[name] = (out / name, method)
    for name, (skills, method) in priors.items():  # the priors before any update: one lock-step, no update
        if not (out / "zero_shot" / name / "metrics.csv").exists():
            ctx.nbdi("rl", "--env", "nbdi/Maze40-v0", "--method", method, "--seed", 0, "--skills", skills,
                     "--steps", 8, "--set", "learning_starts=9", "--set", "eval_episodes=96",
                     "--set", "checkpoint_interval=0", "--out", out / "zero_shot" / name, "--overwrite",
                     log=out / "logs" / f"zero_shot_{name}.log")
    return printed(table, out, grid)
