"""NBDI (and SPiRL, the control) on the 40x40 maze, the RL code against the skill model
(docs/results/maze.md, "One skill model decides NBDI's result on the 40x40 maze").
Two commands, run by make_maze_nbdi_draws.sh:

  python docs/results/maze_nbdi_draws.py convert SKILLS DEST
      a copy of the skill run SKILLS that the rl code of commit 3323ef1 loads: its skill-model
      config has no termination-head options (the head on the decoder's trunk, ``shared``, was its
      only one and has the same weights), so the checkpoint's model config drops them
  python docs/results/maze_nbdi_draws.py table OUT > docs/results/maze_nbdi_draws.md
      the table of the rl runs and zero-shot runs in OUT (and the grid's NBDI and SPiRL runs)

Per rl run: the training episodes that reached the goal (and the env steps of the first), the
evaluations over the second half (mean choice; sampled where the code evaluates both), the KL of
the policy to the prior at the end (without a reward it drifts off the prior as omega falls, one
step per update) and the executed skills' mean length.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import yaml

from nbdi.runs import metric_float, read_metrics

NEW_HEAD_KEYS = ("termination_head", "termination_hidden", "termination_layers")


def convert(src: Path, dst: Path) -> None:
    import torch

    ck = torch.load(src / "checkpoints" / "best.pt", map_location="cpu", weights_only=False)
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


def table(out: Path) -> None:
    grid = Path("runs/maze_baselines/rl")
    runs = [("NBDI", "the grid's (seed 0)", "current", grid / f"nbdi_maze40_v0_s{s}", s) for s in (0, 1, 2)]
    runs += [("NBDI", "the grid's (seed 0)", "3323ef1", out / f"rl_3323ef1_grid_skills_s{s}", s) for s in (0, 1)]
    for k in (1, 2):
        runs += [("NBDI", f"seed {k}", "current", out / f"rl_skills_seed{k}_s{s}", s) for s in (0, 1)]
    runs += [("SPiRL", "the grid's (seed 0)", "current", grid / f"spirl_maze40_v0_s{s}", s) for s in (0, 1, 2)]
    for k in (1, 2):
        runs += [("SPiRL", f"seed {k}", "current", out / f"rl_spirl_skills_seed{k}_s{s}", s) for s in (0, 1)]
    print("## NBDI and SPiRL on nbdi/Maze40-v0: the RL code against the skill model\n")
    print("`sh docs/results/make_maze_nbdi_draws.sh`, then `python docs/results/maze_nbdi_draws.py table "
          f"{out}`. Every run: 300k env steps, the settings of configs/maze_baselines.yaml's NBDI and SPiRL runs; "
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


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "convert":
        convert(Path(sys.argv[2]), Path(sys.argv[3]))
    elif len(sys.argv) == 3 and sys.argv[1] == "table":
        table(Path(sys.argv[2]))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
