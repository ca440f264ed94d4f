"""The kitchen equivalence ladder: skill models that differ in one thing at a time, each fitted
on the same dataset and probed in closed loop (the prior alone picks the skills) on
nbdi/KitchenMKBL-v0. Prints the table of docs/skills.md. Every step is an `nbdi` command, run
one at a time; finished steps are reused, so a rerun only prints.

  python -m nbdi.experiments.studies.kitchen.ladder [--out runs/kitchen_ladder] [--episodes 200] [--seeds 0,1]

Rungs (SPiRL's model and NBDI's differ in the termination input and head, and in the segments):
  1. spirl H10                      fixed 10-step windows, no termination head
  2. nbdi H10, no decision points   every label 0 (threshold above every novelty): segments cut
                                    only by H and the episode end; probed with the head ignored
  2b. the same on SPiRL's segments  no segment cut short by the episode's end: SPiRL's model
                                    exactly (tests/test_skills.py), so rung 1's numbers
  3. nbdi H10, decision points      the data's p97 decision points
  4. nbdi H30, decision points      the paper's setting
  5. spirl H30
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from ...report import bootstrap_interval

RUNGS = {
    "1 spirl H10": {"mode": "spirl", "h": 10, "labels": None, "termination": "threshold"},
    "2 nbdi H10, no decision points, head ignored": {"mode": "nbdi", "h": 10, "labels": "none", "termination": "never"},
    # rung 2 on SPiRL's segments (none cut short by the episode's end): SPiRL's model exactly
    "2b nbdi H10, no decision points, no episode-end segments, head ignored": {
        "mode": "nbdi", "h": 10, "labels": "none", "termination": "never", "set": ["end_cut_segments=false"]},
    "3 nbdi H10, decision points": {"mode": "nbdi", "h": 10, "labels": "p97", "termination": "threshold"},
    "4 nbdi H30, decision points": {"mode": "nbdi", "h": 30, "labels": "p97", "termination": "threshold"},
    "5 spirl H30": {"mode": "spirl", "h": 30, "labels": None, "termination": "threshold"},
}


def nbdi(*argv: str) -> None:
    print("nbdi " + " ".join(argv), file=sys.stderr)
    subprocess.run([sys.executable, "-m", "nbdi", *argv], check=True, stdout=subprocess.DEVNULL)


def demonstrations_score(data: Path, steps: int = 280) -> tuple[float, float]:
    """What the demonstrations themselves score on the downstream task: the subtasks of
    microwave -> kettle -> bottom burner -> light switch completed in that order within the
    task's 280 steps, per episode (mean, fraction with >= 1). A prior that reproduced the data's
    behaviour exactly would score about this in closed loop."""
    import h5py

    from ....envs.kitchen import ALL_TASKS, DOWNSTREAM_TASKS

    order = [list(ALL_TASKS).index(t) for t in DOWNSTREAM_TASKS]
    with h5py.File(data, "r") as f:
        done, starts, lengths = f["steps/tasks_done"][...], f["episodes/starts"][...], f["episodes/lengths"][...]
    scores = []
    for start, n in zip(starts, lengths):
        counted = 0
        for row in done[start:start + min(n, steps)]:
            while counted < len(order) and row[order[counted]]:
                counted += 1
        scores.append(counted)
    x = np.asarray(scores)
    return float(x.mean()), float((x >= 1).mean())


def held_out(out: Path, rung: str, seeds: str) -> tuple[float, ...]:
    """Held-out action MSE, posterior KL, prior NLL and termination F1 at the checkpoint `nbdi
    skills fit` kept (its best epoch), and the probe's termination rate and mean executed skill
    length; each averaged over the seeds."""
    import json

    figures = []
    for seed in [int(s) for s in seeds.split(",")]:
        name = f"rung{rung.split()[0]}_s{seed}"
        with open(out / f"skills_{name}" / "metrics.csv", newline="") as f:
            epochs = [r for r in csv.DictReader(f) if r.get("val_loss")]
        key = "val_skill_loss" if epochs[0].get("val_skill_loss") not in (None, "", "nan") else "val_loss"
        best = min(epochs, key=lambda r: float(r[key]))
        probe = json.loads((out / f"probe_{name}" / "probe.json").read_text())
        figures.append([float(best[k]) if best[k] not in ("", "nan") else math.nan for k in
                        ("val_action_mse", "val_kl", "val_prior_nll", "val_termination_f1")]
                       + [probe["termination_rate"], probe["skill_len_mean"]])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # F1 is NaN for SPiRL's seeds
        return tuple(float(v) for v in np.nanmean(np.asarray(figures), 0))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/kitchen_ladder")
    ap.add_argument("--episodes", type=int, default=200, help="demonstrations (nbdi collect kitchen)")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--probe-episodes", type=int, default=64)
    ap.add_argument("--seeds", default="0", help="training seeds of every skill model")
    ap.add_argument("--rungs", default="1,2,3,4,5")
    ap.add_argument("--reuse", help="another ladder folder whose dataset, novelty model and labels to "
                    "use (a before / after comparison on the same data)")
    ap.add_argument("--collect-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a `nbdi collect kitchen --set` for the demonstrations (repeatable)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a `nbdi skills fit --set` for every NBDI rung (repeatable)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    data, novelty = out / "kitchen.h5", out / "novelty"
    if args.reuse:
        out.mkdir(parents=True, exist_ok=True)
        for name in ("kitchen.h5", "novelty", "labels_p97.h5", "labels_none.h5"):
            if not (out / name).exists():
                (out / name).symlink_to((Path(args.reuse) / name).resolve())
    if not data.exists():
        nbdi("collect", "kitchen", "--episodes", str(args.episodes), "--workers", "2", "--out", str(data),
             *[a for kv in args.collect_set for a in ("--set", kv)])
    if not (novelty / "checkpoints" / "best.pt").exists():
        nbdi("novelty", "fit", "--data", str(data), "--out", str(novelty), "--set", "preset=kitchen")
    labels = {"p97": out / "labels_p97.h5", "none": out / "labels_none.h5"}
    if not labels["p97"].exists():
        nbdi("novelty", "label", "--model", str(novelty), "--data", str(data), "--out", str(labels["p97"]))
    if not labels["none"].exists():  # a threshold above every novelty: no decision point at all
        nbdi("novelty", "label", "--model", str(novelty), "--data", str(data), "--threshold", "1e30",
             "--out", str(labels["none"]))
    rows = []
    chosen = [r for r in RUNGS if r.split()[0] in args.rungs.split(",")]
    for rung in chosen:
        spec = RUNGS[rung]
        returns = []
        for seed in [int(s) for s in args.seeds.split(",")]:
            name = f"rung{rung.split()[0]}_s{seed}"
            skills, probe = out / f"skills_{name}", out / f"probe_{name}"
            if not (skills / "checkpoints" / "best.pt").exists():
                argv = ["skills", "fit", "--data", str(data), "--mode", spec["mode"], "--max-skill-length",
                        str(spec["h"]), "--epochs", str(args.epochs), "--seed", str(seed), "--out", str(skills)]
                if spec["labels"]:
                    argv += ["--labels", str(labels[spec["labels"]])]
                if spec["mode"] == "nbdi":
                    argv += [a for kv in args.set for a in ("--set", kv)]
                argv += [a for kv in spec.get("set", []) for a in ("--set", kv)]
                if (skills / "config.yaml").exists():
                    argv.append("--resume")
                nbdi(*argv)
            if not (probe / "probe.json").exists():
                nbdi("skills", "probe", "--skills", str(skills), "--env", "nbdi/KitchenMKBL-v0", "--episodes",
                     str(args.probe_episodes), "--termination", spec["termination"], "--out", str(probe))
            with open(probe / "metrics.csv", newline="") as f:
                returns += [float(r["return"]) for r in csv.DictReader(f)]
        x = np.asarray(returns)
        lo, hi = bootstrap_interval(x)
        rows.append((rung, len(x), x.mean(), lo, hi, float((x >= 1).mean()), *held_out(out, rung, args.seeds)))
    print(f"{args.episodes} demonstrations, {args.epochs} epochs, seeds {args.seeds}, "
          f"{args.probe_episodes} probe episodes per model (95 % bootstrap intervals); held-out figures at "
          "each model's checkpoint, averaged over the seeds; closed-loop termination rate and skill length "
          "from the probe")
    print("| rung | probe episodes | subtasks per episode, mean [95 %] | episodes with >= 1 subtask | action MSE "
          "| posterior KL | prior NLL | termination F1 | closed-loop termination rate | mean skill length |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rung, n, mean, lo, hi, frac, mse, kl, nll, f1, rate, length in rows:
        f1_text = "-" if math.isnan(f1) else f"{f1:.2f}"
        print(f"| {rung} | {n} | {mean:.3f} [{lo:.3f}, {hi:.3f}] | {frac:.1%} | {mse:.4f} | {kl:.2f} | {nll:.2f} "
              f"| {f1_text} | {rate:.1%} | {length:.1f} |")
    mean, frac = demonstrations_score(data)
    print(f"The demonstrations themselves on the downstream task (first 280 steps): {mean:.3f} subtasks per "
          f"episode, {frac:.1%} with >= 1")
    if math.isnan(rows[0][2]):
        sys.exit(1)


if __name__ == "__main__":
    main()
