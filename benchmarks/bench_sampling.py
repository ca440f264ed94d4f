"""Window-sampling throughput: batches of 128 x 31 steps per second.

  python benchmarks/bench_sampling.py [--transitions 1000000] [--image-transitions 100000]

(1) a 1M-transition vector dataset in memory (state 60, action 9: kitchen-sized), fixed and
    variable-length windows; target >= 1,000 batches/s so sampling never limits training;
(2) an image dataset (32x32x3 views + state 4 + action 2, maze-sized) read lazily from a native
    HDF5 file on disk, and the same data in memory for the ratio.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from nbdi.data import NativeWriter, TrajectoryDataset, read_native

BATCH, LENGTH = 128, 31


def make_vector(n_transitions: int, rng) -> TrajectoryDataset:
    lengths = rng.integers(200, 500, size=n_transitions // 200)
    lengths = lengths[np.cumsum(lengths) <= n_transitions]
    lengths[-1] += n_transitions - lengths.sum()
    n = int(lengths.sum())
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return TrajectoryDataset(
        fields={"observations": rng.standard_normal((n, 60), dtype=np.float32),
                "actions": rng.standard_normal((n, 9), dtype=np.float32)},
        starts=starts, lengths=lengths)


def write_images(path: Path, n_transitions: int, rng) -> None:
    with NativeWriter(path) as w:
        done = 0
        while done < n_transitions:
            t = int(min(rng.integers(100, 500), n_transitions - done))
            # smooth-ish views compress like real ones rather than like noise
            base = rng.integers(0, 4, (1, 32, 32, 3), dtype=np.uint8) * 60
            imgs = np.repeat(base, t, axis=0)
            imgs[np.arange(t), rng.integers(0, 32, t), rng.integers(0, 32, t)] = 255
            w.append({"observations": rng.standard_normal((t, 4), dtype=np.float32),
                      "actions": rng.standard_normal((t, 2), dtype=np.float32), "images": imgs})
            done += t


def rate(fn, seconds: float = 2.0) -> float:
    fn()  # warm-up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--transitions", type=int, default=1_000_000)
    ap.add_argument("--image-transitions", type=int, default=100_000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)

    vec = make_vector(args.transitions, rng)
    fixed = rate(lambda: vec.sample_windows(rng, BATCH, LENGTH))
    variable = rate(lambda: vec.sample_windows(rng, BATCH, LENGTH, min_length=1))
    trans = rate(lambda: vec.sample_transitions(rng, 256))
    print(f"vector, in memory: {vec.num_transitions:,} transitions, {vec.num_episodes} episodes, "
          f"state 60, action 9")
    print(f"  fixed windows    {BATCH}x{LENGTH}: {fixed:8.0f} batches/s  ({fixed / 1000:.1f}x the 1,000/s target)")
    print(f"  variable windows {BATCH}x{LENGTH}: {variable:8.0f} batches/s  ({variable / 1000:.1f}x target)")
    print(f"  transitions (s,a,s') batch 256:  {trans:8.0f} batches/s")

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "images.h5"
        write_images(path, args.image_transitions, rng)
        size_mb = path.stat().st_size / 1e6
        lazy = read_native(path, lazy=True)
        disk = rate(lambda: lazy.sample_windows(rng, BATCH, LENGTH))
        lazy.load(["observations", "actions"])  # the usual set-up: small keys in RAM, images on disk
        mixed = rate(lambda: lazy.sample_windows(rng, BATCH, LENGTH))
        mem = read_native(path, lazy=False)
        inmem = rate(lambda: mem.sample_windows(rng, BATCH, LENGTH))
        lazy.close()
    print(f"images 32x32x3 + state 4 + action 2: {args.image_transitions:,} transitions, "
          f"{size_mb:.0f} MB on disk (lzf)")
    print(f"  lazy from disk   {BATCH}x{LENGTH}: {disk:8.0f} batches/s")
    print(f"  images on disk, state/action in memory: {mixed:8.0f} batches/s")
    print(f"  in memory        {BATCH}x{LENGTH}: {inmem:8.0f} batches/s  (memory/disk = {inmem / disk:.1f}x)")


if __name__ == "__main__":
    main()
