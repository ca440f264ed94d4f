"""Which skill latent the termination head can end a skill with: held-out segments of the
demonstrations, the head read along each segment's recorded states with z from three sources.

- ``posterior``: the posterior's mean, as the skill fit's held-out precision / recall / F1 are
  measured. The posterior sees the segment's actions *and* its termination label (SPEC: q(z | s,
  a, beta)), so this z was told where the segment ends.
- ``prior sample``: z ~ p(z | s_0), as a skill agent starts (its policy is a copy of the prior).
- ``prior mean``: the prior's mean.

A head that fires at the labelled steps with posterior z but not with prior z reads the end from
what the posterior wrote into z, not from the state: in closed loop, where z comes from the prior
or a policy initialised to it, such a head rarely fires and the skills run H steps.

  python -m nbdi.experiments.studies.termination_z_source runs/maze_baselines/skills_nbdi_p90 \
      runs/maze_baselines/skills_nbdi

Prints one markdown table (a row per skill run and z source).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ...config import load_config
from ...data import load_dataset
from ...nets import gaussian_head
from ...skills.data import SkillData
from ...skills.train import LoadedSkills, SkillFitConfig, precision_recall_f1, split_segments


@torch.no_grad()
def z_sources(run: Path, seed: int = 0) -> dict[str, dict[str, float]]:
    cfg = load_config(SkillFitConfig, run / "config.yaml")
    skills = LoadedSkills.load(run, calibrated=False)
    model, meta = skills.model, skills.meta
    if not meta["termination"]:
        raise SystemExit(f"{run}: a SPiRL-mode skill model has no termination head")
    ds = load_dataset(cfg.data)
    data = SkillData(ds, normaliser=skills.normaliser, use_images=bool(meta["uses_images"]),
                     frame_stack=int(meta.get("frame_stack", 2)))
    _, val_seg = split_segments(cfg, ds, skills.horizon, np.asarray(meta["train_episodes"]))
    gen = torch.Generator().manual_seed(seed)
    probs: dict[str, list[np.ndarray]] = {"posterior": [], "prior sample": [], "prior mean": []}
    trues = []
    for lo in range(0, len(val_seg[0]), 512):
        b = data.batch(*(a[lo:lo + 512] for a in val_seg), skills.horizon)
        state, action, mask = b["state"], b["action"], b["mask"]
        feats = model.step_features(b)
        mu_q, _ = model.posterior(feats, action, b["beta"], b["lengths"])
        mu_p, ls_p = gaussian_head(model.prior(model.first_features(b)))
        z_of = {"posterior": mu_q, "prior mean": mu_p,
                "prior sample": mu_p + ls_p.exp() * torch.randn(mu_p.shape, generator=gen)}
        for name, z in z_of.items():
            _, logits = model.decode(z.unsqueeze(1), state, obs_feats=feats)
            probs[name].append(torch.sigmoid(logits)[mask].numpy())
        trues.append((b["beta"] > 0.5)[mask].numpy())
    true = np.concatenate(trues)
    out = {}
    for name, ps in probs.items():
        p_all = np.concatenate(ps)
        prec, rec, f1 = precision_recall_f1(p_all > 0.5, true)
        out[name] = {"precision": prec, "recall": rec, "f1": f1, "fire_rate": float((p_all > 0.5).mean()),
                     "p_at_label": float(p_all[true].mean()), "p_elsewhere": float(p_all[~true].mean())}
    out["labelled rate"] = float(true.mean())
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="NBDI-mode skill run folders (`nbdi skills fit`)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the prior samples")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print("| skills | z | held-out precision / recall / F1 | head fires (p > 0.5) | labelled steps | "
          "mean p at labelled steps | mean p elsewhere |")
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        res = z_sources(run, args.seed)
        for name in ("posterior", "prior sample", "prior mean"):
            r = res[name]
            print(f"| {run.name} | {name} | {r['precision']:.2f} / {r['recall']:.2f} / {r['f1']:.2f} | "
                  f"{100 * r['fire_rate']:.2f} % | {100 * res['labelled rate']:.2f} % | {r['p_at_label']:.3f} | "
                  f"{r['p_elsewhere']:.4f} |")


if __name__ == "__main__":
    main()
