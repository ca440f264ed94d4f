"""Skill-model training throughput, samples (skills) per second, side by side with the reference.

  python benchmarks/bench_skills.py

Kitchen-sized model: state 60, action 9, H = 30, batch 128, LSTM 128, decoder 6x128, prior
6x128. The reference is a hard-coded figure: the authors' SPiRL model at these shapes took about
65 ms per batch-128 step on a 2-core CPU (about 2,000 samples/s, measured once for an earlier
issue); their code is not installed here, so it cannot be timed in the same run, and the ratio
against it is only as good as that figure. Also the maze image model (two stacked 32x32 views +
state 4, action 2), with its convolutions trained and frozen (the model step alone; the whole
`nbdi skills fit` loop is benchmarks/bench_skill_fit.py). Segment lengths are drawn like NBDI
skills (uniform 5-30); "full" uses every step (SPiRL-style fixed length 30). Each shape is timed
in float32 and, where the CPU computes bf16 natively and oneDNN runs its LSTM in bf16, with bf16
autocast (the default ``precision: auto`` picks it there); elsewhere bf16 is skipped with a line.
"""

from __future__ import annotations

import time

import torch

from nbdi.memory import reuse_large_allocations
from nbdi.precision import bf16_lstm_runs, cpu_has_native_bf16
from nbdi.skills.model import SkillModel, SkillModelConfig

REFERENCE_MS = 65.0


def batch(b, h, s, a, full: bool, image=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    lengths = torch.full((b,), h) if full else torch.randint(5, h + 1, (b,), generator=g)
    mask = torch.arange(h)[None] < lengths[:, None]
    out = {"state": torch.randn(b, h, s, generator=g), "action": torch.randn(b, h, a, generator=g),
           "beta": torch.zeros(b, h), "mask": mask, "lengths": lengths}
    if image is not None:
        out["image"] = torch.randint(0, 255, (b, h, *image), dtype=torch.uint8, generator=g)
    return out


def time_steps(model, b, seconds=4.0) -> float:
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, fused=True)

    def step():
        out = model.losses(b)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        opt.step()

    for _ in range(3):
        step()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    return (time.perf_counter() - t0) / n


def main() -> None:
    reuse_large_allocations()  # as every training command does (nbdi/memory.py)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; reference (hard-coded, see the "
          f"docstring): {REFERENCE_MS:.0f} ms/step = {128 / REFERENCE_MS * 1000:.0f} samples/s")
    bf16 = cpu_has_native_bf16() and bf16_lstm_runs()
    print(f"  native bf16 on this CPU: {cpu_has_native_bf16()}; bf16 LSTM runs: {bf16_lstm_runs()}")
    kitchen_ratio = None
    for precision in ("fp32", "bf16"):
        if precision == "bf16" and not bf16:
            print("  bf16: skipped (no native bf16 on this CPU, or oneDNN has no bf16 LSTM here)")
            continue
        kitchen = SkillModel(SkillModelConfig(alpha=5e-4, precision=precision), 60, 9, termination=True)
        for full in (False, True):
            dt = time_steps(kitchen, batch(128, 30, 60, 9, full))
            sps = 128 / dt
            print(f"  {precision} kitchen model, {'all 30 steps' if full else 'lengths 5-30'}: "
                  f"{dt * 1000:6.1f} ms/step, {sps:6.0f} samples/s, "
                  f"{REFERENCE_MS / (dt * 1000):.1f}x the reference (target 3x)")
            if not full:
                kitchen_ratio = max(kitchen_ratio or 0.0, REFERENCE_MS / (dt * 1000))
        maze = SkillModel(SkillModelConfig(precision=precision), 4, 2, termination=True, image_shape=(32, 32, 6))
        b = batch(128, 30, 4, 2, False, image=(32, 32, 6))
        dt = time_steps(maze, b)
        print(f"  {precision} maze image model, lengths 5-30, view encoders trained: {dt * 1000:6.1f} ms/step, "
              f"{128 / dt:6.0f} samples/s")
        maze.freeze_convs()
        dec, prior = maze.conv_features(b["image"].reshape(-1, *b["image"].shape[2:]))
        cached = {k: v for k, v in b.items() if k != "image"}
        cached["dec_conv"] = dec.reshape(*b["mask"].shape, -1)[b["mask"]]
        cached["prior_conv"] = prior.reshape(*b["mask"].shape, -1)[:, 0]
        dt_frozen = time_steps(maze, cached)
        print(f"  {precision} maze image model, lengths 5-30, convolutions frozen (cached outputs): "
              f"{dt_frozen * 1000:6.1f} ms/step, {dt / dt_frozen:.1f}x")
    print(f"  the kitchen model at NBDI's lengths: {kitchen_ratio:.1f}x the hard-coded reference (an earlier issue's "
          "3x was met with bf16 on a CPU with AMX)")


if __name__ == "__main__":
    main()
