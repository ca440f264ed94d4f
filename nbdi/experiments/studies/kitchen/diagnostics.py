"""Per-run diagnostics of the kitchen experiment's agents, for docs/results/kitchen/kitchen.md: what each
agent did besides its final evaluation (the best and last evaluations, gradient updates, the KL to
the prior against delta, executed skill lengths, and the training return at the end).

  python -m nbdi.experiments.studies.kitchen.diagnostics runs/kitchen_results/rl \
      > docs/results/kitchen/kitchen_diagnostics.md
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np


def _col(rows: list[dict], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r.get(key) not in (None, "", "nan") else np.nan for r in rows])


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    root = Path(argv[0] if argv else "runs/kitchen_results/rl")
    print("| run | env steps | updates | eval (mean z): best / last | eval (sampled): best / last "
          "| training return, last 20k steps | KL to the prior, last (delta 5) | executed skill length: "
          "first half / second half |")
    print("|---|---|---|---|---|---|---|---|")
    for run in sorted(p.parent for p in root.glob("*/metrics.csv")):
        with open(run / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        steps = _col(rows, "env_steps")
        ev, evs, ret = _col(rows, "eval_return"), _col(rows, "eval_sample_return"), _col(rows, "return")
        kl, length = _col(rows, "divergence"), _col(rows, "skill_len_mean")
        half = steps > steps[-1] / 2
        flat = run.name.startswith("sac_")
        late = steps > steps[-1] - 20_000
        print(f"| {run.name} | {steps[-1]:.0f} | {float(rows[-1]['updates']):.0f} | {np.nanmax(ev):.2f} / {ev[-1]:.2f} "
              f"| {np.nanmax(evs):.2f} / {evs[-1]:.2f} | {np.nanmean(ret[late]):.2f} "
              f"| {'-' if flat else f'{kl[-1]:.1f}'} "
              f"| {'-' if flat else f'{np.nanmean(length[~half]):.1f} / {np.nanmean(length[half]):.1f}'} |")


if __name__ == "__main__":
    main()
