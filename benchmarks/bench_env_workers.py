"""Kitchen rollout throughput: 8 FrankaKitchen environments in lock-step, in this process against
worker processes (``rl.env_workers``, nbdi/rl/env_workers.py), side by side in one run.

  python benchmarks/bench_env_workers.py [--steps 4000] [--workers 0,1,2] [--repeats 2]
                                         [--skills runs/kitchen_ladder/skills_rung1_s0]

(a) The environments alone: ``EnvBatch.step`` with random actions, env steps per second.
(b) The downstream rollout: the training loop's collector with a skill model's frozen decoder as
    executor and a policy choosing new skills as they end (``--skills``: a `nbdi skills fit`
    folder; without it, the flat-SAC executor), no gradient updates. Env steps per second.
Settings alternate within each repeat, so background load hits them alike; the table gives the
best repeat of each and its ratio to the in-process stepping.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _make(i: int):
    import gymnasium as gym

    import nbdi.envs  # noqa: F401  (registers nbdi/...)

    return gym.make("nbdi/KitchenMKBL-v0")


def bench_envs(workers: int, steps: int, n_envs: int = 8) -> float:
    from nbdi.rl.collector import EnvBatch

    envs = EnvBatch(_make, n_envs, seed=0, workers=workers)
    envs.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, n_envs, 9))
    for t in range(20):  # warm-up
        envs.step(actions[t % 64])
    t0 = time.perf_counter()
    lock_steps = steps // n_envs
    for t in range(lock_steps):
        envs.step(actions[t % 64])
    rate = lock_steps * n_envs / (time.perf_counter() - t0)
    envs.close()
    return rate


def bench_rollout(workers: int, steps: int, skills_dir: str | None, n_envs: int = 8) -> float:
    import torch

    from nbdi.rl.collector import EnvBatch, SMDPCollector
    from nbdi.rl.executor import make_skill_executor
    from nbdi.rl.train import flat_executor

    torch.set_num_threads(1)
    envs = EnvBatch(_make, n_envs, seed=0, workers=workers)
    if skills_dir:
        from nbdi.skills.train import LoadedSkills

        skills = LoadedSkills.load(skills_dir)
        executor, horizon, dim = make_skill_executor(skills.model), skills.horizon, skills.latent_dim
        norm = skills.normaliser
        run = lambda z, s, v: executor(z, norm(s), v)  # noqa: E731
    else:
        run, horizon, dim = flat_executor, 1, 9
    col = SMDPCollector(envs, run, horizon=horizon, gamma=0.99, choice_dim=dim)
    col.reset()
    rng = np.random.default_rng(0)

    def lock_step():
        idx = np.flatnonzero(col.need_choice)
        if len(idx):
            col.set_choices(idx, rng.standard_normal((len(idx), dim)).astype(np.float32).clip(-1, 1))
        col.step()
    for _ in range(20):
        lock_step()
    t0 = time.perf_counter()
    lock_steps = steps // n_envs
    for _ in range(lock_steps):
        lock_step()
    rate = lock_steps * n_envs / (time.perf_counter() - t0)
    envs.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=4000, help="env steps per measurement")
    ap.add_argument("--workers", default="0,1,2", help="settings of rl.env_workers to compare")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--skills", help="a `nbdi skills fit` folder for (b) (default: the flat executor)")
    args = ap.parse_args()
    settings = [int(w) for w in args.workers.split(",")]
    best: dict[tuple[str, int], float] = {}
    for r in range(args.repeats):
        for w in settings:
            for name in ("(a) envs alone", "(b) rollout"):
                rate = (bench_envs(w, args.steps) if name.startswith("(a)")
                        else bench_rollout(w, args.steps, args.skills))
                best[(name, w)] = max(best.get((name, w), 0.0), rate)
                print(f"repeat {r}: {name}, env_workers={w}: {rate:,.0f} env steps/s", flush=True)
    print("\n| measurement | env_workers | env steps/s (best of repeats) | vs in-process |")
    print("|---|---|---|---|")
    for (name, w), rate in best.items():
        base = best.get((name, 0))
        print(f"| {name} | {w} | {rate:,.0f} | {rate / base:.2f}x |" if base else f"| {name} | {w} | {rate:,.0f} | - |")


if __name__ == "__main__":
    main()
