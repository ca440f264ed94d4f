"""PointMaze throughput: env steps/s with and without the view, view rasterisation per frame,
and expert data collection transitions/s.

  python benchmarks/bench_maze.py [--episodes 100]

Targets (issue 4): a view under 20 us per frame when batched; collection >= 2,000 transitions/s
per core.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def steps_per_second(env, n: int = 5000) -> float:
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (n, *env.action_space.shape))
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from nbdi.collect.maze import MazeCollectConfig, collect_maze
    from nbdi.envs.maze_layouts import training_maze
    from nbdi.envs.maze_view import MazeViewRenderer
    from nbdi.envs.point_maze import PointMazeNavEnv, _point_maze_class

    layout = training_maze(0)
    maze_map = [[1 if ch == "#" else 0 for ch in row] for row in layout.rows]
    raw = _point_maze_class()(maze_map=maze_map, continuing_task=False)
    raw_sps = steps_per_second(raw)
    no_view = steps_per_second(PointMazeNavEnv("train:0", view="none"))
    with_view = steps_per_second(PointMazeNavEnv("train:0", view="raster"))
    print("env steps/s (20x20 training maze, random actions, one core)")
    print(f"  gymnasium-robotics PointMazeEnv (reference): {raw_sps:8.0f}")
    print(f"  nbdi PointMazeNavEnv, no view:               {no_view:8.0f}  ({no_view / raw_sps:.2f}x the reference)")
    print(f"  nbdi PointMazeNavEnv, 2 stacked 32x32 views: {with_view:8.0f}  ({with_view / no_view:.2f}x no view)")

    r = MazeViewRenderer(layout)
    uv = np.random.default_rng(0).uniform(1, 21, (256, 2))
    r.render(uv)
    t0 = time.perf_counter()
    for _ in range(50):
        r.render(uv)
    batched = (time.perf_counter() - t0) / 50 / 256 * 1e6
    t0 = time.perf_counter()
    for p in uv[:200]:
        r.render(p)
    single = (time.perf_counter() - t0) / 200 * 1e6
    print("view rasterisation (32x32 RGB, 5 cells across)")
    print(f"  batched (256 positions): {batched:6.1f} us/frame  (target 20: {20 / batched:.1f}x under)")
    print(f"  one at a time:           {single:6.1f} us/frame")

    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            cfg = MazeCollectConfig(episodes=args.episodes, workers=workers)
            s = collect_maze(cfg, Path(tmp) / f"m{workers}.h5", progress=False)
            per_core = s["transitions_per_second"] / workers
            print(f"collection, {workers} worker(s): {s['transitions_per_second']:7.0f} transitions/s "
                  f"({per_core:.0f} per core, target 2,000: {per_core / 2000:.1f}x), "
                  f"success {s['success_rate']:.3f}, {s['bytes'] / 1e6 / args.episodes * 1000:.0f} MB "
                  f"per 1,000 episodes ({s['transitions'] / args.episodes:.0f} steps/episode)")


if __name__ == "__main__":
    main()
