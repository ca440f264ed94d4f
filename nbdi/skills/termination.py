"""The termination head's own phase: after the skill model's epochs, the separate head is trained
again, alone, on the converged model's frozen inputs (docs/skills.md, "Which termination head").

Why a phase of its own. While the VAE trains, the head's inputs (the posterior's z and the
decoder's observation features) move under it; at the results' budgets the maze head that trained
alongside reached held-out F1 0.09 (recall 0.05) and fired at 0.08 % of closed-loop steps against
the data's 3.0 %, while the same MLP trained afterwards on the frozen inputs reached 0.29-0.33 (the
labels' own ceiling, an (s_t, a_t) classifier: 0.41; ``nbdi study termination``). The phase draws
a fresh head, trains it with the BCE of the fit on standardised inputs, and folds the
standardisation into its first layer, so that the model keeps its architecture and every
executor runs it unchanged.

What the head learns at a row is the row's own label (the next row is a decision point), whatever
segment the row sits in (:func:`head_targets`); its inputs are ``[z, features]``. Under the
posterior's z (which saw beta) a head reads the end from z, and in closed loop, where z comes from
the prior or a policy started from it, it fired at 0.01 % of the unseen maze's steps; under prior
samples of z it must read the end from the state (maze: held-out F1 0.13-0.14, 0.6-1.0 % of
closed-loop steps). On the stacking data the state does not predict the labels (the ceiling's F1
0.02): the prior-z head never fires and the posterior-z head does (0.67 %). ``z="posterior"`` is
the fit's default (higher held-out F1 on both).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F

from ..nets import gaussian_head, mlp
from .data import Segments, SkillData
from .model import SkillModel


def head_targets(decision_point: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Per row, what the termination head is trained to say there: the next row of the same episode
    is a decision point (``beta`` on a segment's last step, nbdi.skills.data.nbdi_segments)."""
    dp = np.asarray(decision_point, bool)
    out = np.zeros(len(dp), bool)
    out[:-1] = dp[1:]
    out[(starts + lengths - 1)[lengths > 0]] = False  # an episode's last row has no next row
    return out


@torch.no_grad()
def head_inputs(model: SkillModel, data: SkillData, seg: Segments, h: int, chunk: int = 512, seed: int = 0
                ) -> dict[str, np.ndarray]:
    """Per valid step of the segments ``seg``: the decoder's observation ``features``, the skill z
    from the posterior's mean (``posterior``), the prior's mean and a prior sample at the segment's
    first state (``prior_mean``, ``prior_sample``), the decoded action (posterior z) and the
    target ``beta``."""
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("features", "posterior", "prior_mean", "prior_sample",
                                                          "action", "beta")}
    for lo in range(0, len(seg[0]), chunk):
        b = data.batch(*(a[lo:lo + chunk] for a in seg), h)
        state, m = b["state"], b["mask"]
        feats = model.step_features(b)
        mu_q, _ = model.posterior(feats, b["action"], b["beta"], b["lengths"])
        mu_p, ls_p = gaussian_head(model.prior(model.first_features(b)))
        z_p = mu_p + ls_p.exp() * torch.randn(mu_p.shape, generator=gen)
        parts["features"].append(feats[m].numpy())
        for name, z in (("posterior", mu_q), ("prior_mean", mu_p), ("prior_sample", z_p)):
            parts[name].append(z.unsqueeze(1).expand(*feats.shape[:2], z.shape[-1])[m].numpy())
        action, _ = model.decode(mu_q.unsqueeze(1), state, obs_feats=feats)
        parts["action"].append(action[m].numpy())
        parts["beta"].append((b["beta"] > 0.5)[m].numpy())
    model.train(was_training)
    return {k: np.concatenate(v) for k, v in parts.items()}


def train_head(x: np.ndarray, y: np.ndarray, *, hidden: int = 128, layers: int = 3, steps: int = 3000,
               batch: int = 1024, lr: float = 1e-3, pos_weight: float = 1.0, focal_gamma: float = 0.0,
               standardise: bool = True, seed: int = 0) -> torch.nn.Sequential:
    """An MLP ``x -> logit`` (``layers`` hidden layers of ``hidden``) trained on ``(x, y)``: Adam,
    minibatches drawn with replacement, the BCE with the positives weighted ``pos_weight`` (and,
    with ``focal_gamma`` > 0, the focal loss's factor). With ``standardise`` it trains on inputs
    centred and scaled by their statistics, then folds that into its first layer: the returned
    MLP reads raw inputs. Torch's global random state is left as it was."""
    gen = torch.Generator().manual_seed(seed)
    xt, yt = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    mean = xt.mean(0) if standardise else torch.zeros(xt.shape[1])
    std = xt.std(0).clamp_min(1e-6) if standardise else torch.ones(xt.shape[1])
    with torch.random.fork_rng(devices=[]):  # the initial weights from seed; the global stream untouched
        torch.manual_seed(seed)
        net = mlp(x.shape[1], hidden, layers, 1)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    w = torch.tensor(float(pos_weight))
    for _ in range(steps):
        idx = torch.randint(len(xt), (min(batch, len(xt)),), generator=gen)
        logit = net((xt[idx] - mean) / std)[:, 0]
        target = yt[idx]
        weight = torch.where(target > 0.5, w, torch.ones(()))
        if focal_gamma:
            p_true = torch.where(target > 0.5, torch.sigmoid(logit), torch.sigmoid(-logit))
            weight = weight * (1 - p_true).pow(focal_gamma)
        loss = (weight * F.binary_cross_entropy_with_logits(logit, target, reduction="none")).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    first = net[0]
    with torch.no_grad():  # W ((x - m) / s) + b = (W / s) x + (b - (W / s) m)
        first.weight.div_(std)
        first.bias.sub_(first.weight @ mean)
    return net.eval()


def subsample_segments(seg: Segments, n: int, seed: int) -> Segments:
    """At most ``n`` of the segments ``seg`` (a fixed draw from ``seed``), in their order."""
    if len(seg[0]) <= n:
        return seg
    pick = np.sort(np.random.default_rng(seed).choice(len(seg[0]), n, replace=False))
    return tuple(a[pick] for a in seg)


HEAD_BATCH = 1024
HEAD_PASSES = 30  # the phase's steps stop at this many passes over its rows (small datasets)


Z_SOURCES = ("posterior", "prior", "mixed")


def retrain_head(model: SkillModel, data: SkillData, train_seg: Segments, h: int, *, steps: int, segments: int = 4000,
                 z: str = "posterior", seed: int = 0) -> Optional[dict]:
    """The head phase: a fresh separate head trained on the frozen inputs of (at most ``segments``)
    training segments, in place of ``model``'s, for ``steps`` batches of HEAD_BATCH rows or
    HEAD_PASSES passes over them, whichever is fewer. Returns what it trained on, or None for a
    model without a separate head (its logit is on the decoder: the VAE's training is the head's)."""
    if model.termination_net is None or steps <= 0:
        return None
    d = head_inputs(model, data, subsample_segments(train_seg, segments, seed), h, seed=seed)
    if z == "posterior":
        zs, y = d["posterior"], d["beta"]
    elif z == "prior":
        zs, y = d["prior_sample"], d["beta"]
    else:  # every row twice: under its posterior z and under a prior sample
        zs, y = np.concatenate([d["posterior"], d["prior_sample"]]), np.concatenate([d["beta"], d["beta"]])
        d = {**d, "features": np.concatenate([d["features"], d["features"]])}
    x = np.concatenate([zs, d["features"]], 1)
    steps = min(steps, max(1, -(-HEAD_PASSES * len(x) // HEAD_BATCH)))
    head = train_head(x, y, hidden=model.cfg.termination_hidden, layers=model.cfg.termination_layers,
                      steps=steps, batch=HEAD_BATCH, pos_weight=model.cfg.termination_pos_weight, seed=seed)
    model.termination_net.load_state_dict(head.state_dict())
    return {"steps": steps, "segments": int(min(segments, len(train_seg[0]))), "rows": int(len(x)),
            "positives": float(y.mean()), "z": z}
