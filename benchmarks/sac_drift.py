"""How far apart do SAC update implementations drift, against the reference's own sensitivity?

From one checkpoint of an ``nbdi rl`` run (its ``last.pt`` and the replay buffer it points at),
every variant makes the same updates on the same batches with the same random draws: the
reference, the reference with its critic's weights scaled by ``1 + 1e-6 N(0, 1)`` (how far float
rounding alone carries the reference), and the analytic and compiled updates in float32. Every
``--every`` updates it prints each variant's mean Q and critic loss over the last block and the
distance of its critic and actor weights from the reference's. If an implementation drifts no
further from the reference than the perturbed reference does, the two compute the same update
and differences between long runs are the training's sensitivity to rounding, not a defect.

  python benchmarks/sac_drift.py RUN [--updates 2000] [--every 200]

``RUN``: a run folder whose checkpoint kept its replay buffer (any checkpoint before the last,
or ``--set keep_replay=true``), on vector observations (the analytic updates' domain).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from nbdi.checkpoints import load_checkpoint
from nbdi.config import load_config
from nbdi.defaults import env_family
from nbdi.rl.replay import ReplayBuffer
from nbdi.rl.sac import SAC
from nbdi.rl.sac_updates import make_update
from nbdi.rl.train import RLConfig

PERTURBATION = 1e-6


def load_run(run: Path) -> tuple[RLConfig, dict, ReplayBuffer]:
    cfg = load_config(RLConfig, run / "config.yaml")
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    if ck.get("replay") is None:
        sys.exit(f"{run}: its last checkpoint kept no replay buffer (rerun it with --set keep_replay=true, "
                 "or use a run stopped before its end)")
    path = run / "checkpoints" / ck["replay"]
    with np.load(path) as z:
        n, state_dim, choice_dim = len(z["reward"]), z["state"].shape[1], z["action"].shape[1]
        prior_dim = z["prior_mu"].shape[1] if "prior_mu" in z else 0
        image_shape = tuple(z["image"].shape[1:]) if "image" in z else None
    if image_shape is not None:
        sys.exit(f"{run}: an agent on image views runs the reference update only; nothing to compare")
    replay = ReplayBuffer(n, state_dim, choice_dim, None, prior_dim)
    replay.load(path)
    return cfg, ck, replay


def build(cfg: RLConfig, ck: dict, replay: ReplayBuffer, update: str, perturb: float = 0.0) -> SAC:
    sac_cfg = dataclasses.replace(cfg.sac, update=update, precision="fp32")
    state_dim, choice_dim = replay.data["state"].shape[1], replay.data["action"].shape[1]
    skill_model = None
    if cfg.method != "sac":
        from nbdi.skills.train import LoadedSkills

        skill_model = LoadedSkills.load(cfg.skills).model
    sac = SAC(sac_cfg, state_dim, choice_dim, None, skill_model=skill_model, family=env_family(cfg.env))
    sac.load_state_dict(copy.deepcopy(ck["sac"]))
    if perturb:
        g = torch.Generator().manual_seed(5)
        with torch.no_grad():
            for p in sac.critic.parameters():
                p.mul_(1 + perturb * torch.randn(p.shape, generator=g))
    return sac


def distance(a: torch.nn.Module, b: torch.nn.Module) -> float:
    return float(sum((p.detach() - q.detach()).square().sum() for p, q in zip(a.parameters(), b.parameters())) ** 0.5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--every", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg, ck, replay = load_run(args.run)
    variants = {"reference": build(cfg, ck, replay, "reference"),
                "reference+1e-6": build(cfg, ck, replay, "reference", PERTURBATION),
                "analytic": build(cfg, ck, replay, "analytic"), "compiled": build(cfg, ck, replay, "compiled")}
    updates = {name: make_update(sac) for name, sac in variants.items()}
    history = {name: [] for name in variants}
    print(f"{args.run}: {ck['env_steps']} env steps, {len(replay)} transitions, {ck['sac']['updates']} updates")
    print("updates | " + " | ".join(f"{name}: Q, critic loss, |critic - ref|, |actor - ref|" for name in variants))
    rng = np.random.default_rng(0)
    start = time.time()
    for i in range(1, args.updates + 1):
        batch = replay.sample(cfg.sac.batch_size, rng)
        for name, update in updates.items():
            torch.manual_seed(1000 + i)  # the same draws for every variant
            history[name].append(update(batch))
        if i % args.every == 0:
            ref = variants["reference"]
            cells = []
            for name, sac in variants.items():
                block = history[name][-args.every:]
                q, loss = np.mean([m["q"] for m in block]), np.mean([m["critic_loss"] for m in block])
                drift = distance(sac.critic, ref.critic), distance(sac.actor, ref.actor)
                cells.append(f"{q:+.4f}, {loss:.5f}, {drift[0]:.3g}, {drift[1]:.3g}")
            print(f"{i:7d} | " + " | ".join(cells) + f"   ({time.time() - start:.0f} s)", flush=True)
    ref = variants["reference"]
    perturbed = variants["reference+1e-6"]
    base = (distance(perturbed.critic, ref.critic), distance(perturbed.actor, ref.actor))
    for name in ("analytic", "compiled"):
        print(f"{name}: critic drift {distance(variants[name].critic, ref.critic) / base[0]:.2f}x, actor drift "
              f"{distance(variants[name].actor, ref.actor) / base[1]:.2f}x the perturbed reference's")


if __name__ == "__main__":
    main()
