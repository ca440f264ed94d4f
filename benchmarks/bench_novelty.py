"""ICM throughput: training and scoring transitions per second, vector and image observations.

  python benchmarks/bench_novelty.py

Vector: kitchen-sized (state 60, action 9, encoder 120, forward 120). Image: maze-sized (two
stacked 32x32 RGB views + state 4, action 2, conv 8/16/32, forward 52). Batch 150 (paper).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from nbdi.novelty.icm import ICM, ICMConfig


def bench(icm: ICM, batch: dict, seconds: float = 3.0) -> tuple[float, float]:
    opt = torch.optim.Adam(icm.parameters(), lr=1e-3)
    n_b = batch["state"].shape[0]

    def train_step():
        ls = icm.losses(batch["state"], batch["action"], batch["next_state"], batch.get("image"),
                        batch.get("next_image"))
        opt.zero_grad(set_to_none=True)
        ls["loss"].backward()
        opt.step()

    def run(fn, seconds):
        fn()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            fn()
            n += 1
        return n / (time.perf_counter() - t0)

    train = run(train_step, seconds) * n_b
    score_batch = {k: v.repeat(4096 // n_b + 1, *([1] * (v.ndim - 1)))[:4096] for k, v in batch.items()}
    score = run(lambda: icm.novelty(score_batch["state"], score_batch["action"], score_batch["next_state"],
                                    score_batch.get("image"), score_batch.get("next_image")), seconds) * 4096
    return train, score


def main() -> None:
    rng = np.random.default_rng(0)
    b = 150
    vec = {"state": torch.randn(b, 60), "action": torch.rand(b, 9) * 2 - 1, "next_state": torch.randn(b, 60)}
    icm_v = ICM(ICMConfig(obs="state", forward_hidden=120), 60, 9)
    img = {"state": torch.randn(b, 4), "action": torch.rand(b, 2) * 2 - 1, "next_state": torch.randn(b, 4),
           "image": torch.from_numpy(rng.integers(0, 255, (b, 32, 32, 6), dtype=np.uint8)),
           "next_image": torch.from_numpy(rng.integers(0, 255, (b, 32, 32, 6), dtype=np.uint8))}
    icm_i = ICM(ICMConfig(obs="both", forward_hidden=52), 4, 2, image_shape=(32, 32, 6))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {b}")
    for name, icm, batch in (("vector (kitchen sizes)", icm_v, vec), ("image+state (maze sizes)", icm_i, img)):
        train, score = bench(icm, batch)
        print(f"  {name:26s} training {train:9.0f} transitions/s ({1000 * b / train:.1f} ms/step), "
              f"scoring {score:9.0f} transitions/s")


if __name__ == "__main__":
    main()
