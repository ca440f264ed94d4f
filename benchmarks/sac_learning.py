"""Do two SAC update implementations learn alike? Runs ``nbdi rl`` for each variant and seed,
one run at a time, and prints, per variant, the final evaluation, the mean evaluation over the
second half of training and the mean diagnostics (critic loss, Q, divergence, omega) with 95 %
intervals over seeds. The runs reuse their folders (``--resume``), so a rerun only prints.

  python benchmarks/sac_learning.py pendulum                  # flat SAC on Pendulum-v1, 15k steps
  python benchmarks/sac_learning.py kitchen --skills RUN      # skill SAC on nbdi/KitchenMKBL-v0

Variants: ``--variants reference,analytic:fp32,compiled:auto`` (``update:precision``; the
default compares the analytic float32 update with the compiled update at ``precision=auto``).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from nbdi.experiments.report import t975
from nbdi.runs import read_metrics

TASKS = {
    "pendulum": ["--env", "Pendulum-v1", "--method", "sac", "--steps", "15000", "--envs", "1",
                 "--set", "learning_starts=1000", "--set", "log_interval=1000", "--set", "eval_interval=2500",
                 "--set", "eval_episodes=5", "--set", "checkpoint_interval=15000", "--set", "sac.omega_init=1.0"],
    "kitchen": ["--env", "nbdi/KitchenMKBL-v0", "--method", "spirl", "--steps", "40000", "--envs", "8",
                "--set", "learning_starts=2000", "--set", "log_interval=2000", "--set", "eval_interval=8000",
                "--set", "eval_episodes=8", "--set", "checkpoint_interval=40000"],
}
DIAGNOSTICS = ("critic_loss", "q", "divergence", "omega")


def _column(rows: list[dict], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows if r.get(key) not in (None, "", "nan")])


def summarise(run: Path) -> dict[str, float]:
    rows = read_metrics(run)
    steps = _column(rows, "env_steps")
    evals = [(float(r["env_steps"]), float(r["eval_return"])) for r in rows if r.get("eval_return") not in (None, "")]
    last = steps.max()
    out = {"final eval return": evals[-1][1],
           "eval return, second half": float(np.mean([v for s, v in evals if s > last / 2]))}
    for key in DIAGNOSTICS:
        values = _column(rows, key)
        out[key] = float(values.mean()) if len(values) else math.nan
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("task", choices=sorted(TASKS))
    ap.add_argument("--skills", help="skill run folder (kitchen)")
    ap.add_argument("--variants", default="analytic:fp32,compiled:auto")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default="runs/sac_learning")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    table: dict[str, list[dict]] = {}
    for variant in args.variants.split(","):
        update, _, precision = variant.partition(":")
        precision = precision or "fp32"
        for seed in seeds:
            run = Path(args.out) / args.task / f"{update}_{precision}" / f"seed{seed}"
            argv = [sys.executable, "-m", "nbdi", "rl", *TASKS[args.task], "--out", str(run), "--seed", str(seed),
                    "--set", f"sac.update={update}", "--set", f"sac.precision={precision}"]
            if args.skills:
                argv += ["--skills", args.skills]
            if (run / "config.yaml").exists():
                argv.append("--resume")
            print(" ".join(argv[2:]), file=sys.stderr)
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
            table.setdefault(variant, []).append(summarise(run))
    keys = list(next(iter(table.values()))[0])
    print(f"{args.task}, seeds {args.seeds}: mean [95 % interval] over seeds")
    print("| variant | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for variant, runs in table.items():
        cells = []
        for key in keys:
            values = np.array([r[key] for r in runs])
            half = t975(len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values)) if len(values) > 1 else math.nan
            cells.append(f"{values.mean():.4g} [{values.mean() - half:.4g}, {values.mean() + half:.4g}]")
        print(f"| {variant} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
