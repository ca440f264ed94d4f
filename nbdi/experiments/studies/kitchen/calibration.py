"""The table of nbdi study kitchen --only calibration: per skill model, the calibrated gains of
the arm joints and the fingers, the held-out action MSE before and after, and the prior alone in
closed loop on nbdi/KitchenMKBL-v0 with the raw and the calibrated decoder (64 episodes each,
95 % bootstrap intervals).

  python -m nbdi.experiments.studies.kitchen.calibration runs/calib > docs/results/kitchen/kitchen_calibration.md
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from ...report import bootstrap_interval

MODELS = (("spirl10", "SPiRL H 10, 10 epochs"), ("spirl30", "SPiRL H 10, 30 epochs"),
          ("nbdi10", "NBDI H 30, 10 epochs"))


def probe_cell(folder: Path) -> str:
    with open(folder / "metrics.csv", newline="") as f:
        x = np.asarray([float(r["return"]) for r in csv.DictReader(f)])
    lo, hi = bootstrap_interval(x)
    return f"{x.mean():.3f} [{lo:.3f}, {hi:.3f}], {(x >= 1).mean():.1%}"


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "runs/calib")
    print("| skills | gain, arm joints 1-7 | gain, fingers | held-out action MSE: raw / calibrated "
          "| prior alone, raw decoder: subtasks [95 %], episodes >= 1 | calibrated decoder |")
    print("|---|---|---|---|---|---|")
    for name, label in MODELS:
        if not (out / f"calibration_{name}.json").exists():
            continue
        cal = json.loads((out / f"calibration_{name}.json").read_text())
        g = np.asarray(cal["action_gain"])
        print(f"| {label} | {', '.join(f'{v:.3f}' for v in g[:7])} | {', '.join(f'{v:.3f}' for v in g[7:])} "
              f"| {cal['action_mse_raw']:.4f} / {cal['action_mse_calibrated']:.4f} "
              f"| {probe_cell(out / f'probe_{name}_raw')} | {probe_cell(out / f'probe_{name}_cal')} |")


if __name__ == "__main__":
    main()
