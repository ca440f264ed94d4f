"""Block-stacking throughput: env steps/s without and with the views (5-block data scenes and the
11-block downstream task), view rasterisation per frame (one at a time and batched), and expert
data collection transitions/s.

  python benchmarks/bench_stacking.py [--episodes 50]

Target (issue 23): at least 2,000 env steps/s per core with views.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from bench_maze import steps_per_second  # the same loop (benchmarks/ is on the path of its scripts)


def per_frame_us(fn, reps: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=50)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    import torch

    torch.set_num_threads(1)
    from nbdi.collect.stacking import StackingCollectConfig, collect_stacking
    from nbdi.envs.stacking import StackingEnv, rasterise_views

    print("env steps/s (random actions, one core)")
    for name, kw in (("data scene, 5 blocks", {}),
                     ("downstream, 11 blocks", {"n_blocks": 11, "layout": "row", "table_half": 1.2,
                                                "max_episode_steps": 1000})):
        none = steps_per_second(StackingEnv(view="none", **kw))
        raster = steps_per_second(StackingEnv(view="raster", **kw))
        print(f"  {name}: no view {none:7.0f}, with views {raster:7.0f} ({raster / none:.2f}x)")
    env = StackingEnv(n_blocks=11, layout="row", table_half=1.2)
    env.reset(seed=0)
    g, b = env.gripper_joints[None], env.block_poses[None]
    one = per_frame_us(lambda: rasterise_views(g, b, 1.2), 2000)
    batch = 64
    gb, bb = np.repeat(g, batch, 0), np.repeat(b, batch, 0)
    batched = per_frame_us(lambda: rasterise_views(gb, bb, 1.2), 50) / batch
    print(f"view rasterisation, 11 blocks: {one:.1f} us per frame one at a time, {batched:.1f} us per frame "
          f"in batches of {batch} ({one / batched:.1f}x)")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "s.h5"
        s = collect_stacking(StackingCollectConfig(episodes=args.episodes), out, progress=False)
        print(f"collection ({args.episodes} episodes, 1 worker): {s['transitions_per_second']:.0f} transitions/s, "
              f"success {s['success_rate']:.3f}, {s['bytes'] / 1e6 / args.episodes * 1000:.0f} MB per 1,000 episodes")


if __name__ == "__main__":
    main()
