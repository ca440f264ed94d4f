"""The real `nbdi skills fit` loop on maze views, side by side: view encoders trained throughout
(``encoder_steps: null``, the default) against frozen after a warm-up (``encoder_steps: K``), both
NBDI at H 30, batch 128, in one run on this CPU.

  python benchmarks/bench_skill_fit.py [--steps 40] [--episodes 200] [--warmup 300]

Data: ``nbdi collect maze`` episodes (random 20x20 mazes, two stacked 32x32 views + state), with
decision points drawn at random on 3 % of the rows (the 97th-percentile rule's rate; the loop's
cost depends on the segments' lengths, not on where they fall). Each fit runs 3 epochs of
``--steps`` steps with its validation; the steps/s of an epoch come from the metrics' elapsed
times, so the frozen fit's freeze (at the start of its second epoch here) and its one pass over the
dataset's views are timed apart from its steady state. Whole fits of the results' budget (1,500
steps) and of a long fit (15,000) with a warm-up of ``--warmup`` steps are then projected from the
measured parts. The target line compares the default's loop with the loop before this issue: the
same loop, so it reads short until a fast path that keeps the held-out figures is the default
(docs/skills.md, "Frozen view encoders": frozen after 300 steps, the maze's held-out action MSE
stays ~50 % above the joint fit's).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

from nbdi.collect.maze import MazeCollectConfig, collect_maze
from nbdi.data import load_dataset
from nbdi.novelty.io import write_labels
from nbdi.novelty.labels import segment, summarise
from nbdi.runs import read_metrics
from nbdi.skills.model import SkillModelConfig
from nbdi.skills.train import SkillFitConfig, fit_skills

TARGET = 6.0  # issue 53: whole-fit steps/s against the loop with the encoders trained throughout


def make_data(root: Path, episodes: int) -> tuple[Path, Path]:
    data = root / "maze.h5"
    collect_maze(MazeCollectConfig(episodes=episodes, workers=1), data, progress=False)
    ds = load_dataset(data)
    novelty = (np.random.default_rng(0).random(ds.num_transitions) < 0.03).astype(float)
    seg = segment(novelty, ds.starts, ds.lengths, 0.5, 30)
    labels = write_labels(root / "labels.h5", novelty, ds.starts, ds.lengths, seg,
                          summarise(seg, 0.5, None, 30, "state_action", "threshold"))
    ds.close()
    return data, Path(labels)


def epoch_rates(run: Path, steps: int) -> list[float]:
    """Steps per second of each epoch (its steps and its validation)."""
    elapsed = [0.0] + [float(r["elapsed_s"]) for r in read_metrics(run)]
    return [steps / (b - a) for a, b in zip(elapsed[:-1], elapsed[1:])]


def freeze_seconds(run: Path) -> float:
    for line in (run / "log.txt").read_text().splitlines():
        if "view encoders frozen" in line:
            return float(line.rsplit("(", 1)[1].split(" s)")[0])
    return 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=40, help="steps per epoch (3 epochs per fit)")
    ap.add_argument("--episodes", type=int, default=200, help="maze episodes (200: the results configs' data)")
    ap.add_argument("--warmup", type=int, default=300, help="joint steps before the freeze, for the projections")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        data, labels = make_data(root, args.episodes)
        common = dict(data=str(data), labels=str(labels), mode="nbdi", epochs=3, steps_per_epoch=args.steps,
                      model=SkillModelConfig(termination_head="shared", precision="fp32"))
        fit_skills(SkillFitConfig(encoder_steps=None, **common), root / "joint", progress=False)
        fit_skills(SkillFitConfig(encoder_steps=args.steps, **common), root / "frozen", progress=False)
        joint = epoch_rates(root / "joint", args.steps)
        frozen = epoch_rates(root / "frozen", args.steps)
        cache_s = freeze_seconds(root / "frozen")
        n_rows = load_dataset(data).num_transitions
    r_joint, r_frozen = float(np.mean(joint[1:])), frozen[2]
    print(f"  {n_rows} rows; per epoch of {args.steps} steps (steps/s): encoders trained throughout "
          f"{' / '.join(f'{r:.2f}' for r in joint)}; frozen at step {args.steps} "
          f"{' / '.join(f'{r:.2f}' for r in frozen)} (its view features of every row: {cache_s:.1f} s)")
    print(f"  steady state: {r_frozen:.1f} against {r_joint:.2f} steps/s, {r_frozen / r_joint:.1f}x")
    warmup = args.warmup
    ratios = {}
    for total in (1_500, 15_000):
        t_joint = total / r_joint
        t_frozen = min(warmup, total) / r_joint + cache_s + max(0, total - warmup) / r_frozen
        ratios[total] = t_joint / t_frozen
        print(f"  a fit of {total} steps, warm-up {warmup}: {t_joint:.0f} s -> {t_frozen:.0f} s, "
              f"{ratios[total]:.1f}x")
    default = 1.0 if SkillFitConfig().encoder_steps is None else ratios[15_000]
    print(f"target skill-fit-images measured {default:.1f} required {TARGET:.1f} "
          f"{'ok' if default >= TARGET else 'short'} (the default fit of 15,000 steps against the joint loop; "
          f"frozen after {warmup}: {ratios[15_000]:.1f})")


if __name__ == "__main__":
    main()
