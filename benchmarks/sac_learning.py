"""Do two SAC update implementations learn alike? Runs ``nbdi rl`` for each variant and seed,
one run at a time, and prints, per variant, the final evaluation, the mean evaluation over the
second half of training and the mean diagnostics (critic loss, Q, divergence, omega) with 95 %
intervals over seeds. The runs reuse their folders (``--resume``), so a rerun only prints.

  python benchmarks/sac_learning.py pendulum                  # flat SAC on Pendulum-v1, 15k steps
  python benchmarks/sac_learning.py kitchen --skills RUN      # skill SAC on nbdi/KitchenMKBL-v0
  python benchmarks/sac_learning.py pendulum-skills --skills RUN   # skill SAC on Pendulum-v1
  python benchmarks/sac_learning.py maze20-nbdi --skills RUN --compare sac.critic_obs=views,state
  python benchmarks/sac_learning.py maze20-sac --compare sac.critic_obs=views,state

Pendulum skills: demonstrations from a trained flat policy, then a SPiRL skill model on them:

  python benchmarks/sac_learning.py demos --policy runs/sac_learning/pendulum/reference_fp32/seed0 \
      --out runs/sac_learning/pendulum_demos.h5
  nbdi skills fit --data runs/sac_learning/pendulum_demos.h5 --mode spirl --epochs 5 \
      --set preset=none --out runs/sac_learning/pendulum_skills

Variants: ``--variants reference,analytic:fp32,compiled:auto`` (``update:precision``; the
default compares the analytic float32 update with the compiled update at ``precision=auto``), or
``--compare KEY=V1,V2,...``: the values of one ``--set`` key, on the default update. Every variant
runs the same seeds; the differences to the first variant are paired by seed. On the maze the
evaluations' success rates (the policy's mean and its samples) are reported beside the return.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from nbdi.checkpoints import load_checkpoint
from nbdi.experiments.report import t975
from nbdi.runs import read_metrics

TASKS = {
    "pendulum": ["--env", "Pendulum-v1", "--method", "sac", "--steps", "15000", "--envs", "1",
                 "--set", "learning_starts=1000", "--set", "log_interval=1000", "--set", "eval_interval=2500",
                 "--set", "eval_episodes=5", "--set", "checkpoint_interval=15000", "--set", "sac.omega_init=1.0"],
    "pendulum-skills": ["--env", "Pendulum-v1", "--method", "spirl", "--steps", "20000", "--envs", "4",
                        "--set", "learning_starts=1000", "--set", "log_interval=1000", "--set", "eval_interval=2500",
                        "--set", "eval_episodes=5", "--set", "checkpoint_interval=20000"],
    # NBDI's maze skills on the 20x20 evaluation maze (the data's mazes are 20x20), 8 environments
    "maze20-nbdi": ["--env", "nbdi/Maze20-v0", "--method", "nbdi", "--steps", "40000", "--envs", "8",
                    "--set", "learning_starts=2000", "--set", "log_interval=2000", "--set", "eval_interval=5000",
                    "--set", "eval_episodes=16", "--set", "checkpoint_interval=40000"],
    "maze20-sac": ["--env", "nbdi/Maze20-v0", "--method", "sac", "--steps", "40000", "--envs", "8",
                   "--set", "learning_starts=2000", "--set", "log_interval=2000", "--set", "eval_interval=5000",
                   "--set", "eval_episodes=16", "--set", "checkpoint_interval=40000",
                   "--set", "updates_per_choice=0.125"],
    "kitchen": ["--env", "nbdi/KitchenMKBL-v0", "--method", "spirl", "--steps", "40000", "--envs", "8",
                "--set", "learning_starts=2000", "--set", "log_interval=2000", "--set", "eval_interval=8000",
                "--set", "eval_episodes=8", "--set", "checkpoint_interval=40000"],
}
DIAGNOSTICS = ("critic_loss", "q", "divergence", "omega")


def _column(rows: list[dict], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows if r.get(key) not in (None, "", "nan")])


EVALUATIONS = ("eval_return", "eval_success", "eval_sample_success")


def summarise(run: Path) -> dict[str, float]:
    rows = read_metrics(run)
    steps = _column(rows, "env_steps")
    last = steps.max()
    out = {}
    for key in EVALUATIONS:
        evals = [(float(r["env_steps"]), float(r[key])) for r in rows if r.get(key) not in (None, "", "nan")]
        if key != "eval_return" and not evals:
            continue
        name = key.replace("eval_", "eval ").replace("_", " ")
        out[f"final {name}"] = evals[-1][1]
        out[f"{name}, second half"] = float(np.mean([v for s, v in evals if s > last / 2]))
    for key in DIAGNOSTICS:
        values = _column(rows, key)
        out[key] = float(values.mean()) if len(values) else math.nan
    return out


def write_demos(policy_run: str, out: str, episodes: int = 100, seed: int = 0) -> None:
    """Pendulum episodes of a trained flat SAC policy (sampled actions, in [-1, 1]) as a native dataset."""
    import gymnasium as gym
    import torch

    from nbdi.data.native import NativeWriter
    from nbdi.rl.networks import GaussianActor

    ck = load_checkpoint(Path(policy_run) / "checkpoints" / "policy.pt")
    sac_cfg = ck["config"]["sac"]
    actor = GaussianActor(3, 1, None, sac_cfg["actor_hidden"], sac_cfg["actor_layers"])
    actor.load_state_dict(ck["actor"])
    env = gym.make("Pendulum-v1")
    torch.manual_seed(seed)
    with NativeWriter(out, attrs={"source": f"Pendulum-v1, sampled actions of {policy_run}"}) as writer:
        for e in range(episodes):
            obs, _ = env.reset(seed=seed + e)
            states, actions = [], []
            done = False
            while not done:
                with torch.no_grad():
                    mu, logstd = actor(torch.as_tensor(obs, dtype=torch.float32)[None])
                    u = torch.tanh(mu + logstd.exp() * torch.randn_like(mu))[0].numpy()
                states.append(obs)
                actions.append(u)
                obs, _, term, trunc, _ = env.step(2.0 * u)
                done = term or trunc
            writer.append({"observations": np.asarray(states, np.float32), "actions": np.asarray(actions, np.float32)},
                          final={"observations": np.asarray(obs, np.float32)})
    print(f"wrote {out}: {episodes} episodes", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("task", choices=sorted(TASKS) + ["demos"])
    ap.add_argument("--policy", help="demos: a flat SAC run on Pendulum-v1")
    ap.add_argument("--skills", help="skill run folder (kitchen)")
    ap.add_argument("--variants", default="analytic:fp32,compiled:auto")
    ap.add_argument("--compare", help="KEY=V1,V2,...: compare these values of one --set key instead")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default="runs/sac_learning")
    args = ap.parse_args()
    if args.task == "demos":
        write_demos(args.policy, args.out)
        return
    seeds = [int(s) for s in args.seeds.split(",")]
    table: dict[str, list[dict]] = {}
    if args.compare:
        key, _, values = args.compare.partition("=")
        variants = {f"{key}={v}": ["--set", f"{key}={v}"] for v in values.split(",")}
    else:
        variants = {}
        for variant in args.variants.split(","):
            update, _, precision = variant.partition(":")
            variants[f"{update}_{precision or 'fp32'}"] = ["--set", f"sac.update={update}", "--set",
                                                           f"sac.precision={precision or 'fp32'}"]
    for variant, sets in variants.items():
        for seed in seeds:
            run = Path(args.out) / args.task / variant.replace("/", "_") / f"seed{seed}"
            argv = [sys.executable, "-m", "nbdi", "rl", *TASKS[args.task], "--out", str(run), "--seed", str(seed),
                    *sets]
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
    first = next(iter(table))
    for variant, runs in list(table.items())[1:]:
        cells = []
        for key in keys:
            d = np.array([r[key] - f[key] for r, f in zip(runs, table[first])])
            half = t975(len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else math.nan
            cells.append(f"{d.mean():+.4g} [{d.mean() - half:+.4g}, {d.mean() + half:+.4g}]")
        print(f"| {variant} - {first} (paired) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
