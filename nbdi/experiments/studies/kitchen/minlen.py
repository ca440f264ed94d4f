"""Groups of kitchen agents side by side (docs/results/kitchen/kitchen.md, "chains of one-step skills"):
per group of seeds, the evaluations (sampled and mean choice, the second half's mean and the final
one), the critic (its largest mean Q over the run and its last loss), gradient updates and the
share of executed skills of 1-5 steps. Mean +- standard deviation over the group's runs, or with
``--ci`` first the 95 % Student t interval as the results tables write it.

  python -m nbdi.experiments.studies.kitchen.minlen "NBDI=runs/kitchen_results/rl/nbdi_*" \\
      "NBDI, min_skill_length 5=runs/kitchen_minlen/nbdi_m5_s*" "SPiRL=runs/kitchen_results/rl/spirl_*"
"""

from __future__ import annotations

import glob
import sys
from pathlib import Path

import numpy as np
import yaml


def run_figures(run: Path) -> dict[str, float]:
    from ....experiments.report import fresh_evaluations
    from ....runs import metric_float, read_metrics

    rows = read_metrics(run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())

    def col(key: str) -> np.ndarray:
        return np.array([metric_float(r.get(key)) for r in rows])

    steps = col("env_steps")
    # the rows that hold a new evaluation after half the run, as `nbdi report` reads them
    late = fresh_evaluations(steps, cfg) & (steps > steps[-1] / 2) & np.isfinite(col("eval_return"))
    return {"sampled, second half": np.mean(col("eval_sample_return")[late]),
            "sampled, final": col("eval_sample_return")[-1],
            "mean choice, second half": np.mean(col("eval_return")[late]),
            "mean choice, final": col("eval_return")[-1],
            "largest mean Q": np.nanmax(col("q")), "critic loss, last": col("critic_loss")[-1],
            "updates": col("updates")[-1], "skills of 1-5 steps": np.nanmean(col("skill_len_1_5")),
            "env steps": steps[-1]}


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    from ....experiments.report import ci_cell

    args = argv
    ci = bool(args) and args[0] == "--ci"
    groups = []
    for arg in args[ci:]:
        label, pattern = arg.rsplit("=", 1)  # a label may hold "=", a run folder's path does not
        runs = sorted(Path(p).parent for p in glob.glob(f"{pattern}/metrics.csv"))
        if not runs:
            raise SystemExit(f"{pattern}: no run folder with a metrics.csv")
        groups.append((label, [run_figures(r) for r in runs]))
    keys = list(groups[0][1][0])
    print("| | " + " | ".join(f"{label} ({len(figs)} seeds)" for label, figs in groups) + " |")
    print("|---|" + "---|" * len(groups))
    for key in keys:
        cells = []
        for _, figs in groups:
            x = np.array([f[key] for f in figs])
            fmt = ".0f" if key in ("updates", "env steps") else ".3f" if "loss" in key else ".2f"
            if ci:
                cells.append(ci_cell(list(x), fmt))
            else:
                cells.append(f"{x.mean():{fmt}} +- {x.std():{fmt}}" if len(x) > 1 else f"{x[0]:{fmt}}")
        print(f"| {key} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
