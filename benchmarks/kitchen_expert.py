"""The scripted kitchen expert's success rates (issue: >= 95 % per subtask over 50 episodes;
chains of 4 subtasks >= 90 % within 450 steps, earlier subtasks not undone).

  python benchmarks/kitchen_expert.py [EPISODES]      # default 50; ~10 minutes on one core

Styles are drawn as in ``nbdi collect kitchen`` (speed 0.8-1.2, jitter 0-1.5 cm, 0-10 warm-up
steps). A chain succeeds when its last subtask counts (in order) within 450 steps with every
subtask still done at that step.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from nbdi.collect.kitchen import KitchenCollectConfig, run_episode, sample_tasks
from nbdi.collect.kitchen_expert import Style
from nbdi.envs.kitchen import ALL_TASKS, KitchenTaskEnv


def style(rng) -> Style:
    cfg = KitchenCollectConfig()
    return Style(speed=float(rng.uniform(*cfg.speed)), jitter=float(rng.uniform(*cfg.jitter)),
                 warmup_steps=int(rng.integers(cfg.warmup_steps[0], cfg.warmup_steps[1] + 1)))


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    t0 = time.perf_counter()
    print(f"per subtask, {n} episodes each:")
    for task in ALL_TASKS:
        env = KitchenTaskEnv(tasks=[task], max_episode_steps=280)
        ok, lengths = 0, []
        for i in range(n):
            rng = np.random.default_rng(1000 + i)
            _, meta, _ = run_episode(env, [task], style(rng), rng, seed=i, max_steps=280)
            ok += meta["success"]
            lengths.append(meta["length"])
        env.close()
        print(f"  {task:14s} {ok}/{n} = {ok / n:.2f}  (steps: median {np.median(lengths):.0f}, max {max(lengths)})")
    print(f"chains of 4 subtasks (orders as in the dataset), {n} episodes, limit 450 steps:")
    ok, lengths = 0, []
    for i in range(n):
        rng = np.random.default_rng(5000 + i)
        tasks = sample_tasks(rng, 4, 4)
        env = KitchenTaskEnv(tasks=tasks, max_episode_steps=450)
        _, meta, _ = run_episode(env, tasks, style(rng), rng, seed=i, max_steps=450)
        env.close()
        ok += meta["success"]
        lengths.append(meta["length"])
        if not meta["success"]:
            print(f"  failed: {tasks} -> completed {meta['completed']}")
    print(f"  {ok}/{n} = {ok / n:.2f}  (steps: median {np.median(lengths):.0f}, 90th percentile "
          f"{np.percentile(lengths, 90):.0f}, max {max(lengths)})")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
