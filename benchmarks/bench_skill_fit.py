"""The real `nbdi skills fit` loop on maze views, side by side in one run on this CPU: NBDI at H 30,
batch 128, with the view encoders' convolutions

- trained throughout (the default, ``encoder_steps: null``),
- frozen after a warm-up (``encoder_steps: K``),
- taken from the novelty module and frozen from the first step (``view_convs: NOVELTY_RUN``).

  python benchmarks/bench_skill_fit.py [--steps 40] [--episodes 200] [--warmup 300]

Data: ``nbdi collect maze`` episodes (random 20x20 mazes, two stacked 32x32 views + state), with
decision points drawn at random on 3 % of the rows (the 97th-percentile rule's rate; the loop's
cost depends on the segments' lengths, not on where they fall). The novelty run is a 20-step ICM
fit: its weights do not change the cost. Each skill fit runs 3 epochs of ``--steps`` steps with
its validation; an epoch's steps/s come from the metrics' elapsed times, so a freeze and its one
pass over the dataset's views (timed apart, from the run's log) stay out of the steady state.
Whole fits of the results' budget (1,500 steps) and of a long fit (15,000) are then projected from
the measured parts. The held-out figures of each route at the same steps are in docs/skills.md,
"Fast image fits". The target line compares the default's loop with the loop before issue 53
(a hard-coded figure, see BEFORE_STEPS_PER_S).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from nbdi.collect.maze import MazeCollectConfig, collect_maze
from nbdi.data import load_dataset
from nbdi.data.preprocess import Normaliser, split_episodes
from nbdi.novelty.io import write_labels
from nbdi.novelty.labels import segment, summarise
from nbdi.novelty.train import NoveltyFitConfig, fit_novelty
from nbdi.runs import read_metrics
from nbdi.skills.data import SkillData
from nbdi.skills.model import SkillModel, SkillModelConfig
from nbdi.skills.train import SkillFitConfig, fit_skills, split_segments

TARGET = 6.0  # issue 53: whole-fit steps/s against the loop before the issue
# The loop before issue 53 (commit e2498bc: uint8 views stacked with their padding, fresh pages for
# every large tensor), measured by this benchmark's joint fit on an AMD EPYC with AVX2, 2 threads.
# Hard-coded: that loop's code is gone, so it cannot run beside today's; on another CPU the ratio
# against it is only indicative (rerun the old commit there for a figure of its own).
BEFORE_STEPS_PER_S = 3.37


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
        if "convolutions frozen" in line:
            return float(line.rsplit("(", 1)[1].split(" s)")[0])
    return 0.0


def conv_floor(data: Path, labels: Path, repeats: int = 10) -> tuple[float, int]:
    """The view encoders' own forward and backward pass on one training batch's views (NBDI, H 30,
    batch 128: the valid steps' stacks for the decoder side, the first steps' for the prior), in
    seconds (median), and the frames it convolves: a fit that trains the convolutions cannot step
    faster than this, whatever the rest of its step costs."""
    cfg = SkillFitConfig(data=str(data), labels=str(labels), mode="nbdi",
                         model=SkillModelConfig(termination_head="shared", precision="fp32", alpha=0.01))
    ds = load_dataset(data)
    train_eps, _ = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)
    obs = np.asarray(ds["observations"][...], np.float32).reshape(ds.num_transitions, -1)
    skill_data = SkillData(ds, normaliser=Normaliser.fit(obs), use_images=True)
    train, _ = split_segments(cfg, ds, 30, train_eps)
    h, w, c = ds.step_shape("images")
    model = SkillModel(cfg.model, obs.shape[1], skill_data.actions.shape[1], image_shape=(h, w, 2 * c))
    pick = np.random.default_rng(0).integers(0, len(train[0]), cfg.batch_size)
    batch = skill_data.batch(*(a[pick] for a in train), 30)
    times = []
    for _ in range(repeats + 2):
        t = time.perf_counter()
        (model.dec_obs.conv(batch["views"]).sum() + model.prior_obs.conv(batch["first_views"]).sum()).backward()
        times.append(time.perf_counter() - t)
    ds.close()
    return float(np.median(times[2:])), int(len(batch["views"]) + len(batch["first_views"]))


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
        fit_novelty(NoveltyFitConfig(data=str(data), steps=20, eval_every=20, state_novelty_steps=0), root / "icm",
                    progress=False)
        common = dict(data=str(data), labels=str(labels), mode="nbdi", epochs=3, steps_per_epoch=args.steps,
                      model=SkillModelConfig(termination_head="shared", precision="fp32"))
        fit_skills(SkillFitConfig(encoder_steps=None, **common), root / "joint", progress=False)
        fit_skills(SkillFitConfig(encoder_steps=args.steps, **common), root / "warmup", progress=False)
        fit_skills(SkillFitConfig(view_convs=str(root / "icm"), **common), root / "novelty", progress=False)
        rates = {name: epoch_rates(root / name, args.steps) for name in ("joint", "warmup", "novelty")}
        cache_s = {name: freeze_seconds(root / name) for name in ("warmup", "novelty")}
        n_rows = load_dataset(data).num_transitions
        floor_s, frames = conv_floor(data, labels)
    r_joint = float(np.mean(rates["joint"][1:]))
    r_frozen = {"warmup": rates["warmup"][2], "novelty": float(np.mean(rates["novelty"][1:]))}
    print(f"  {n_rows} rows; steps/s per epoch of {args.steps} steps (the freeze's pass over the views: warm-up "
          f"{cache_s['warmup']:.1f} s, novelty convs {cache_s['novelty']:.1f} s):")
    for name, label in (("joint", "convolutions trained throughout (default)"),
                        ("warmup", f"frozen at step {args.steps}"), ("novelty", "the novelty module's, frozen")):
        print(f"    {label:44s} {' / '.join(f'{r:.2f}' for r in rates[name])}")
    print(f"  steady state, frozen: {r_frozen['warmup']:.1f} / {r_frozen['novelty']:.1f} against {r_joint:.2f} "
          f"steps/s: {r_frozen['warmup'] / r_joint:.1f}x / {r_frozen['novelty'] / r_joint:.1f}x")
    ratio = {}
    for total in (1_500, 15_000):
        t_joint = total / r_joint
        after = max(0, total - args.warmup) / r_frozen["warmup"]
        t_warm = min(args.warmup, total) / r_joint + cache_s["warmup"] + after
        t_nov = cache_s["novelty"] + total / r_frozen["novelty"]
        ratio[total] = {"warmup": t_joint / t_warm, "novelty": t_joint / t_nov}
        print(f"  a fit of {total} steps: {t_joint:.0f} s; warm-up {args.warmup} then frozen {t_warm:.0f} s "
              f"({ratio[total]['warmup']:.1f}x); novelty convs {t_nov:.0f} s ({ratio[total]['novelty']:.1f}x)")
    cfg = SkillFitConfig()
    t_before = 15_000 / BEFORE_STEPS_PER_S
    t_default = 15_000 / r_joint if cfg.encoder_steps is None and not cfg.view_convs else 15_000 / r_joint / ratio[
        15_000]["novelty"]
    default = t_before / t_default
    print(f"  against the loop before issue 53 ({BEFORE_STEPS_PER_S} steps/s, hard-coded: see the source): the default "
          f"{default:.2f}x, novelty convs {default * ratio[15_000]['novelty']:.1f}x, warm-up "
          f"{default * ratio[15_000]['warmup']:.1f}x")
    ceiling = 1.0 / floor_s
    print(f"  floor: the view encoders' convolutions alone, forward and backward on one batch's views "
          f"({frames} frames), "
          f"{floor_s * 1000:.0f} ms: a fit that trains them runs at most {ceiling:.1f} steps/s, "
          f"{ceiling / BEFORE_STEPS_PER_S:.1f}x the loop before (the target's {TARGET:.0f}x needs "
          f"{TARGET * BEFORE_STEPS_PER_S:.1f} steps/s: reachable only with frozen, cached convolutions)")
    print(f"target skill-fit-images measured {default:.2f} required {TARGET:.1f} "
          f"{'ok' if default >= TARGET else 'short'} (the default fit of 15,000 steps against the loop before)")


if __name__ == "__main__":
    main()
