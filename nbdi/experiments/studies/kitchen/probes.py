"""The kitchen experiment's skill priors alone in closed loop (before any RL), from the probes that
nbdi study kitchen --only results runs: a markdown table for docs/results/kitchen/kitchen.md.

  python -m nbdi.experiments.studies.kitchen.probes runs/kitchen_results > docs/results/kitchen/kitchen_probes.md
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from ...report import bootstrap_interval
from .ladder import demonstrations_score


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "runs/kitchen_results")
    print("| prior | z | episodes | subtasks per episode, mean [95 %] | episodes with >= 1 subtask "
          "| closed-loop termination rate | mean skill length |")
    print("|---|---|---|---|---|---|---|")
    for method, name in (("spirl", "SPiRL (H 10)"), ("nbdi", "NBDI (H 30)")):
        for z in ("sample", "mean"):
            probe = out / f"probe_{method}_{z}"
            with open(probe / "metrics.csv", newline="") as f:
                x = np.asarray([float(r["return"]) for r in csv.DictReader(f)])
            summary = json.loads((probe / "probe.json").read_text())
            lo, hi = bootstrap_interval(x)
            print(f"| {name} | {z} | {len(x)} | {x.mean():.3f} [{lo:.3f}, {hi:.3f}] | {(x >= 1).mean():.1%} "
                  f"| {summary['termination_rate']:.1%} | {summary['skill_len_mean']:.1f} |")
    mean, frac = demonstrations_score(out / "data.h5")
    print(f"\nThe demonstrations themselves on the downstream task (first 280 steps): {mean:.3f} subtasks per "
          f"episode, {frac:.1%} with >= 1.")


if __name__ == "__main__":
    main()
