"""Which termination head learns the decision points: the labels' own ceiling, and candidate heads
trained on a fitted skill model's frozen inputs (docs/skills.md, "Which termination head").

What a head learns. Segments start at every step; one that ends at a decision point carries
``beta = 1`` on its last step, the step *before* the decision point (nbdi.skills.data), so the
head's target at row ``t`` is "row ``t + 1`` of the same episode is a decision point", whatever
segment row ``t`` sits in (:func:`head_targets`). The head reads ``[z, decoder features of s_t]``
(the separate head's input).

- **The labels' ceiling**: a plain classifier on the labelled pairs ``(s_t, a_t)`` (the novelty
  module's own features of ``s_t`` and its view, joined by ``a_t``) trained on the skill fit's
  training episodes, its decision threshold chosen there, scored on the held-out episodes: the F1
  that the labels allow a predictor that sees the state and the action taken (the head sees the
  state and the skill, not the next state the novelty was scored on).
- **Candidate heads** (:data:`CANDIDATES`): the separate head's MLP trained on the fitted model's
  frozen inputs (posterior z of the training segments) with each loss, so that only the head
  differs; scored on the held-out segments at p > 0.5 (as ``nbdi rl`` decides) and at the
  threshold that maximises F1 on the training segments, with z from the posterior and from the
  prior's mean (as an agent starts).

``compare_heads`` returns every figure; ``python -m nbdi.experiments.studies.termination`` writes
the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Union

import numpy as np
import torch

from ..config import load_config, require_choice
from ..data import TrajectoryDataset, load_dataset
from ..novelty.data import TransitionData
from ..novelty.io import read_labels
from ..novelty.train import NoveltyModel
from ..skills.data import SkillData
from ..skills.termination import head_inputs, head_targets, subsample_segments, train_head
from ..skills.train import LoadedSkills, SkillFitConfig, precision_recall_f1, split_segments


@dataclass(frozen=True)
class HeadLoss:
    """How a candidate head is trained on the frozen inputs."""

    name: str
    pos_weight: Union[float, str] = 1.0  # BCE weight of the positives; "balanced": (1 - rate) / rate
    focal_gamma: float = 0.0  # > 0: focal loss (1 - p_t)^gamma times the (weighted) BCE
    # what the head reads: "posterior" [posterior z, features] (the separate head's input while the
    # VAE trains); "posterior+action" that and the decoded action; "prior" [z ~ p(z | s_0), features]
    # (the target is the row's, whatever the skill: a head may learn it under the z an agent starts
    # from); "state" the features alone
    inputs: str = "posterior"
    standardise: bool = True  # the inputs centred and scaled by their training statistics

    def __post_init__(self) -> None:
        require_choice(self.inputs, "inputs", INPUTS)


INPUTS = ("posterior", "posterior+action", "prior", "state")
CANDIDATES = (
    HeadLoss("BCE"),
    HeadLoss("BCE, prior z", inputs="prior"),
    HeadLoss("BCE, positives x4", 4.0),
    HeadLoss("BCE, balanced", "balanced"),
    HeadLoss("focal (gamma 2), balanced", "balanced", 2.0),
    HeadLoss("BCE x4, + decoded action", 4.0, inputs="posterior+action"),
    HeadLoss("BCE x4, prior z", 4.0, inputs="prior"),
    HeadLoss("BCE x4, state alone", 4.0, inputs="state"),
)


def head_input(d: dict[str, np.ndarray], inputs: str, z: str) -> np.ndarray:
    """A candidate's input rows from :func:`head_inputs`' arrays, with the z of source ``z``
    (``posterior``, ``prior_mean`` or ``prior_sample``) where it reads one."""
    if inputs == "state":
        return d["features"]
    if inputs == "prior" and z == "posterior":  # trained on prior samples
        z = "prior_sample"
    x = np.concatenate([d[z], d["features"]], 1)
    return np.concatenate([x, d["action"]], 1) if inputs == "posterior+action" else x


def _pos_weight(loss: HeadLoss, y: np.ndarray) -> float:
    if loss.pos_weight == "balanced":
        rate = max(float(y.mean()), 1e-6)
        return (1.0 - rate) / rate
    return float(loss.pos_weight)


def train_classifier(x: np.ndarray, y: np.ndarray, loss: HeadLoss, *, steps: int = 3000, hidden: int = 128,
                     layers: int = 3, seed: int = 0) -> torch.nn.Module:
    """:func:`nbdi.skills.termination.train_head` with ``loss``'s weighting and standardisation."""
    return train_head(x, y, hidden=hidden, layers=layers, steps=steps, pos_weight=_pos_weight(loss, y),
                      focal_gamma=loss.focal_gamma, standardise=loss.standardise, seed=seed)


@torch.no_grad()
def probabilities(net: torch.nn.Module, x: np.ndarray, chunk: int = 65536) -> np.ndarray:
    xt = torch.as_tensor(x, dtype=torch.float32)
    return np.concatenate([torch.sigmoid(net(xt[i:i + chunk])[:, 0]).numpy() for i in range(0, len(xt), chunk)])


def best_threshold(p: np.ndarray, y: np.ndarray) -> float:
    """The decision threshold on ``p`` with the highest F1 on ``(p, y)`` (over p's quantiles)."""
    grid = np.unique(np.quantile(p, np.linspace(0.5, 0.9995, 400)))
    f1s = [precision_recall_f1(p > t, y)[2] for t in grid]
    return float(grid[int(np.argmax(f1s))])


def scores(p: np.ndarray, y: np.ndarray, threshold: float) -> dict[str, float]:
    prec, rec, f1 = precision_recall_f1(p > threshold, y)
    return {"precision": prec, "recall": rec, "f1": f1, "fire_rate": float((p > threshold).mean())}


# ----------------------------------------------------------------------------- the labels' ceiling
@torch.no_grad()
def novelty_pair_features(novelty: NoveltyModel, ds: TrajectoryDataset, rows: np.ndarray,
                          chunk: int = 2048) -> np.ndarray:
    """``[phi(s_t), a_t]`` of ``rows``: the novelty module's encoder features of the state (and its
    stacked view) joined by the action taken."""
    data = TransitionData(ds, use_images=novelty.use_images, frame_stack=novelty.cfg.frame_stack,
                          normaliser=novelty.normaliser)
    out = []
    for lo in range(0, len(rows), chunk):
        b = data.batch(rows[lo:lo + chunk])
        out.append(torch.cat([novelty.icm.encode(b["state"], b.get("image")), b["action"]], -1).numpy())
    return np.concatenate(out)


def label_ceiling(novelty: NoveltyModel, ds: TrajectoryDataset, target: np.ndarray, train_eps: np.ndarray,
                  *, max_train_rows: int = 60_000, steps: int = 3000, seed: int = 0) -> dict[str, float]:
    """The F1 the labels allow an ``(s_t, a_t)`` classifier (balanced BCE, threshold chosen on the
    training episodes), on the held-out episodes' rows."""
    episode = ds.episode_ids()
    valid = np.ones(len(target), bool)
    valid[(ds.starts + ds.lengths - 1)[ds.lengths > 0]] = False  # no next row: no target
    train_rows = np.flatnonzero(valid & np.isin(episode, train_eps))
    val_rows = np.flatnonzero(valid & ~np.isin(episode, train_eps))
    rng = np.random.default_rng(seed)
    if len(train_rows) > max_train_rows:
        train_rows = np.sort(rng.choice(train_rows, max_train_rows, replace=False))
    x_tr, x_va = novelty_pair_features(novelty, ds, train_rows), novelty_pair_features(novelty, ds, val_rows)
    y_tr, y_va = target[train_rows], target[val_rows]
    net = train_classifier(x_tr, y_tr, HeadLoss("ceiling", "balanced"), steps=steps, hidden=128, layers=2, seed=seed)
    tau = best_threshold(probabilities(net, x_tr), y_tr)
    return {**scores(probabilities(net, x_va), y_va, tau), "threshold": tau, "rate": float(y_va.mean()),
            "train_rows": int(len(train_rows)), "held_out_rows": int(len(val_rows))}


# ----------------------------------------------------------------------------- candidate heads
@torch.no_grad()
def fitted_head(skills: LoadedSkills, x: np.ndarray) -> Optional[np.ndarray]:
    """The fitted model's own termination probabilities on head inputs ``x`` (a separate head), or None."""
    net = skills.model.termination_net
    if net is None:
        return None
    return torch.sigmoid(net(torch.as_tensor(x))[:, 0]).numpy()


def compare_heads(skills_run: str | Path, novelty_run: Optional[str | Path] = None, *,
                  candidates: tuple[HeadLoss, ...] = CANDIDATES, steps: int = 3000, train_segments: int = 4000,
                  seed: int = 0, echo: Callable[[str], None] = lambda msg: None) -> dict:
    """The labels' ceiling (with ``novelty_run``) and every candidate head on the NBDI skill run's
    frozen inputs, against the run's own head: the figures of docs/skills.md's head table."""
    cfg = load_config(SkillFitConfig, Path(skills_run) / "config.yaml")
    skills = LoadedSkills.load(skills_run, calibrated=False)
    if not skills.model.termination:
        raise ValueError(f"{skills_run}: a SPiRL-mode skill model has no termination head")
    ds = load_dataset(cfg.data)
    labels = read_labels(cfg.labels)
    target = head_targets(labels.decision_point, ds.starts, ds.lengths)
    train_eps = np.asarray(skills.meta["train_episodes"])
    out: dict = {"skills": str(skills_run), "labels": cfg.labels, "data": cfg.data,
                 "decision_point_rate": float(np.asarray(labels.decision_point).mean())}
    if novelty_run is not None:
        echo("the labels' ceiling: an (s_t, a_t) classifier")
        out["ceiling"] = label_ceiling(NoveltyModel.load(novelty_run), ds, target, train_eps, steps=steps, seed=seed)
    data = SkillData(ds, normaliser=skills.normaliser, use_images=skills.uses_images, frame_stack=skills.frame_stack)
    train_seg, val_seg = split_segments(cfg, ds, skills.horizon, train_eps)
    echo(f"head inputs: {min(train_segments, len(train_seg[0]))} training and {len(val_seg[0])} held-out segments")
    tr = head_inputs(skills.model, data, subsample_segments(train_seg, train_segments, seed), skills.horizon,
                     seed=seed)
    va = head_inputs(skills.model, data, val_seg, skills.horizon, seed=seed + 1)
    out["held_out_rate"] = float(va["beta"].mean())
    rows = []
    own = fitted_head(skills, head_input(va, "posterior", "posterior"))
    if own is not None:
        own_prior = fitted_head(skills, head_input(va, "posterior", "prior_mean"))
        phase = (f"its own phase, {cfg.termination_z} z" if cfg.termination_steps else "trained with the VAE")
        rows.append({"head": f"the fit's own ({phase})",
                     "posterior": scores(own, va["beta"], 0.5), "prior_mean": scores(own_prior, va["beta"], 0.5)})
    for loss in candidates:
        echo(f"candidate head: {loss.name}")
        x_tr = head_input(tr, loss.inputs, "posterior")
        net = train_classifier(x_tr, tr["beta"], loss, steps=steps, seed=seed)
        tau = best_threshold(probabilities(net, x_tr), tr["beta"])
        p_va = probabilities(net, head_input(va, loss.inputs, "posterior"))
        p_prior = probabilities(net, head_input(va, loss.inputs, "prior_mean"))
        rows.append({"head": loss.name, "inputs": loss.inputs, "threshold": tau,
                     "posterior": scores(p_va, va["beta"], 0.5), "prior_mean": scores(p_prior, va["beta"], 0.5),
                     "posterior_tuned": scores(p_va, va["beta"], tau),
                     "prior_mean_tuned": scores(p_prior, va["beta"], tau)})
    out["heads"] = rows
    return out


def heads_table(res: dict) -> str:
    """The markdown table of :func:`compare_heads`' figures."""
    ceiling = res.get("ceiling")
    lines = [f"Labels: {res['labels']} (decision points {100 * res['decision_point_rate']:.1f} % of the steps; the "
             f"head's positives {100 * res['held_out_rate']:.1f} % of the held-out segments' steps)."]
    if ceiling:
        lines.append(f"The labels' ceiling ((s_t, a_t) classifier, held-out episodes): precision / recall / F1 "
                     f"{ceiling['precision']:.2f} / {ceiling['recall']:.2f} / {ceiling['f1']:.2f}.")
    lines += ["", "| head | posterior z, p > 0.5: P / R / F1, fires | prior-mean z, p > 0.5: F1, fires | "
                  "tuned threshold | posterior z, tuned: P / R / F1, fires | prior-mean z, tuned: F1, fires |"
                  + (" F1 / ceiling (best) |" if ceiling else ""),
              "|---|---|---|---|---|---|" + ("---|" if ceiling else "")]

    def cell(s: Optional[dict], full: bool) -> str:
        if s is None:
            return "-"
        head = f"{s['precision']:.2f} / {s['recall']:.2f} / {s['f1']:.2f}" if full else f"{s['f1']:.2f}"
        return f"{head}, {100 * s['fire_rate']:.1f} %"

    for r in res["heads"]:
        best = max(r["posterior"]["f1"], r.get("posterior_tuned", {}).get("f1", 0.0))
        tau = f"{r['threshold']:.3f}" if "threshold" in r else "-"
        row = (f"| {r['head']} | {cell(r['posterior'], True)} | {cell(r['prior_mean'], False)} | {tau} | "
               f"{cell(r.get('posterior_tuned'), True)} | {cell(r.get('prior_mean_tuned'), False)} |")
        if ceiling:
            row += f" {best / ceiling['f1']:.2f} |" if ceiling["f1"] > 0 and math.isfinite(best) else " - |"
        lines.append(row)
    return "\n".join(lines) + "\n"
