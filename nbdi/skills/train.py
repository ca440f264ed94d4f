"""Training the skill model, its validation metrics, and the runtime API used by RL.

``fit_skills`` trains on segments of the training episodes (``nbdi`` or ``spirl`` mode), evaluates
on held-out episodes after every epoch (action reconstruction MSE; termination precision, recall
and F1 at p > 0.5; KL to N(0, I); prior NLL of the posterior mean), keeps ``checkpoints/best.pt``
(the model RL loads: the final epoch, or with ``checkpoint: loss`` the lowest validation loss) and
``checkpoints/last.pt`` (everything needed to resume), writes the metrics CSV and loss curves; the
summary's held-out figures are best.pt's epoch's (``kept_epoch``). ``LoadedSkills.load(run)`` gives
the runtime API: batched over environments, ``prior(obs)`` and ``act(z, obs) -> actions,
termination probabilities``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from ..checkpoints import load_checkpoint
from ..config import from_dict, read_yaml_mapping, require, require_choice, require_ranges
from ..data import DatasetError, TrajectoryDataset, float32_conversions, load_dataset
from ..data.preprocess import Normaliser, split_episodes
from ..defaults import FAMILIES, MAX_SKILL_LENGTH, SPIRL_SKILL_LENGTH
from ..envs import dataset_family
from ..images import frames_to_nchw
from ..io import atomic_path, write_json_atomic
from ..memory import reuse_large_allocations
from ..novelty.io import read_labels
from ..novelty.train import NoveltyModel
from ..plots import plot_curves
from ..precision import bf16_lstm_runs, resolve_precision
from ..progress import progress_bar
from ..runs import Run, best_checkpoint, read_metrics
from ..seeding import derive_seed, seed_everything
from .calibration import (
    CALIBRATION_FILE,
    action_gain,
    checkpoint_digest,
    fold_action_gain,
    forget_calibration,
    held_out_actions,
    read_action_gain,
)
from .data import Segments, SkillData, cumsum_segments, fixed_segments, nbdi_segments
from .model import DEFAULT_ALPHA, SkillModel, SkillModelConfig
from .termination import Z_SOURCES, retrain_head

MODES = ("nbdi", "spirl")
CHECKPOINT_RULES = ("last", "loss")  # SkillFitConfig.checkpoint


@dataclass
class SkillFitConfig:
    data: str = ""
    labels: str = ""  # nbdi mode: labels.h5 from `nbdi novelty label`
    mode: str = "nbdi"  # nbdi (variable length, termination head) | spirl (fixed length)
    max_skill_length: Optional[int] = None  # H; unset: MAX_SKILL_LENGTH (nbdi), SPIRL_SKILL_LENGTH (spirl)
    # nbdi mode: also train on segments that the episode's end cuts short (no decision point, fewer
    # than H steps left); spirl mode never does (its windows are H steps inside an episode)
    end_cut_segments: bool = True
    model: SkillModelConfig = field(default_factory=SkillModelConfig)
    preset: str = "auto"  # auto | maze | kitchen | stacking | none: alpha per env family (nbdi.defaults)
    obs: str = "auto"  # state | both (state + views) | auto (both when the data has views)
    frame_stack: int = 2
    epochs: int = 20
    steps_per_epoch: Optional[int] = None  # default: segments / batch size (one pass)
    batch_size: int = 128
    lr: float = 1e-3
    val_fraction: float = 0.1
    val_segments: int = 2048
    seed: int = 0
    threads: int = 0
    # image data (docs/skills.md, "Fast image fits"): the view encoders' conv stacks train with the
    # rest for this many steps, then freeze; their output is computed once per row and the rest of the
    # fit (the projections to image_features included) trains on it, ~3.5x faster per step, at a cost in
    # the decoder's held-out action MSE. Unset (default): the convolutions train throughout
    encoder_steps: Optional[int] = None
    # image data: a `nbdi novelty fit` run on the same views whose ICM conv stack (the same layers)
    # becomes both view encoders' convolutions, frozen from the first step (encoder_steps unset or 0)
    view_convs: str = ""
    # fit a per-dimension action gain on the held-out segments at the end (RUN/calibration.json,
    # applied whenever the model is loaded; `nbdi skills calibrate`, docs/skills.md)
    calibrate: bool = False
    # the epoch checkpoints/best.pt (the model RL loads) keeps: `last` (the final epoch, as SPiRL's
    # reference keeps its final weights) or `loss` (the lowest held-out loss). The held-out loss is
    # no guide across epochs: its KL terms grow as the posterior learns to carry each skill, so it
    # can be lowest before the decoder has learnt anything (a maze NBDI fit kept epoch 1 of 10, its
    # termination head silent: docs/skills.md "Which epoch is kept")
    checkpoint: str = "last"
    # nbdi mode, separate head: after the epochs, a fresh head trained alone for this many steps
    # (batches of 1,024 rows, at most 30 passes over them) on the kept model's frozen inputs of at
    # most termination_segments training segments (nbdi.skills.termination; docs/skills.md, "Which
    # termination head"); 0: the head that trained with the VAE is kept
    termination_steps: int = 3000
    termination_segments: int = 4000
    # the z the phase's head learns under: "posterior" (its mean, as the head trains beside the VAE;
    # z was told where the segment ends), "prior" (a sample of p(z | s_0) per segment, as an agent
    # that starts from the prior draws its skills: the head must read the end from the state), or
    # "mixed" (each row under both). Measured (docs/skills_termination.md): posterior has the higher
    # held-out F1 on the maze and stacking data and is the one that fires in closed loop on stacking
    # (0.67 % of steps; prior 0 %, the state there does not predict the labels: ceiling F1 0.02);
    # on the unseen 40x40 maze only prior fires (0.6-1.0 %; posterior 0.01 %)
    termination_z: str = "posterior"

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("max_skill_length", "frame_stack", "epochs", "steps_per_epoch",
                                           "batch_size", "val_segments", "termination_segments"),
                       at_least_zero=("threads", "encoder_steps", "termination_steps"), positive_finite=("lr",),
                       fraction=("val_fraction",))
        require(not (self.view_convs and self.encoder_steps), "encoder_steps",
                "unset or 0 with view_convs (it freezes the convolutions from the first step)", self.encoder_steps)
        require_choice(self.checkpoint, "checkpoint", CHECKPOINT_RULES)
        require_choice(self.termination_z, "termination_z", Z_SOURCES)


def horizon(cfg: SkillFitConfig) -> int:
    return cfg.max_skill_length or (MAX_SKILL_LENGTH if cfg.mode == "nbdi" else SPIRL_SKILL_LENGTH)


def split_segments(cfg: SkillFitConfig, ds: TrajectoryDataset, h: int, train_eps: np.ndarray
                   ) -> tuple[Segments, Segments]:
    """The training and held-out segments of a fit: every segment of the training episodes, and
    at most ``cfg.val_segments`` of the held-out ones (a fixed draw from the seed)."""
    if cfg.mode == "nbdi":
        if not cfg.labels:
            raise DatasetError("nbdi mode needs --labels (from `nbdi novelty label`)", path=cfg.data)
        labels = read_labels(cfg.labels)
        labels.check_matches(ds)
        if labels.summary.get("segmentation") == "cumsum":
            seg = cumsum_segments(labels.novelty, ds.starts, ds.lengths, float(labels.summary["threshold"]), h,
                                  end_cut=cfg.end_cut_segments)
        else:
            seg = nbdi_segments(labels.decision_point, ds.starts, ds.lengths, h, end_cut=cfg.end_cut_segments)
    else:
        seg = fixed_segments(ds.starts, ds.lengths, h)
    seg_ep = ds.episode_ids()[seg[0]] if len(seg[0]) else np.zeros(0, np.int64)
    tr = np.isin(seg_ep, train_eps)
    train_seg = tuple(a[tr] for a in seg)
    val_seg = tuple(a[~tr] for a in seg)
    if len(train_seg[0]) == 0:
        longest = int(ds.lengths[train_eps].max()) if len(train_eps) else 0
        need = (f"SPiRL's fixed-length segments need episodes of at least H = {h} steps" if cfg.mode == "spirl" else
                "a segment needs a step" if cfg.end_cut_segments else
                f"with end_cut_segments false a segment needs H = {h} steps or a decision point before its end")
        raise DatasetError(f"no training segment: {need}, and the longest training episode has {longest} (a smaller "
                           "--max-skill-length, or longer episodes)", path=cfg.data)
    if len(val_seg[0]) > cfg.val_segments:
        pick = np.sort(np.random.default_rng(cfg.seed + 1).choice(len(val_seg[0]), cfg.val_segments, replace=False))
        val_seg = tuple(a[pick] for a in val_seg)
    return train_seg, val_seg


class LoadedSkills:
    """A trained skill model for RL: prior and closed-loop decoder, batched over environments."""

    def __init__(self, model: SkillModel, normaliser: Normaliser, meta: dict):
        self.model, self.normaliser, self.meta = model.eval(), normaliser, meta
        self.horizon = int(meta["horizon"])
        self.uses_images = bool(meta["uses_images"])
        self.frame_stack = int(meta.get("frame_stack", 2))

    @classmethod
    def load(cls, run: str | Path, *, calibrated: bool = True) -> "LoadedSkills":
        """The model of ``run/checkpoints/best.pt``; with ``calibrated`` (default) and a
        ``run/calibration.json`` (`nbdi skills calibrate`), its action gain folded into the decoder."""

        ck = load_checkpoint(best_checkpoint(run, "skill model", "nbdi skills fit"))
        meta = ck["meta"]
        model = SkillModel(SkillModelConfig.from_saved(ck["model_cfg"]), meta["state_dim"], meta["action_dim"],
                           termination=meta["termination"],
                           image_shape=tuple(meta["image_shape"]) if meta["image_shape"] else None)
        model.load_state_dict(ck["model"])
        gain = read_action_gain(run, meta["action_dim"]) if calibrated else None
        if gain is not None:
            fold_action_gain(model, gain)
        meta = dict(meta, action_gain=gain.tolist() if gain is not None else None)
        return cls(model, Normaliser.from_state_dict(ck["normaliser"]), meta)

    @property
    def latent_dim(self) -> int:
        return self.model.cfg.latent_dim

    def _obs(self, state: np.ndarray, image: Optional[np.ndarray]):
        s = torch.from_numpy(self.normaliser(np.asarray(state, np.float32).reshape(len(state), -1)))
        img = torch.from_numpy(np.asarray(image)) if (self.uses_images and image is not None) else None
        if self.uses_images and img is None:
            raise ValueError("this skill model reads views: pass image=(E, H, W, 3*frame_stack)")
        return s, img

    @torch.no_grad()
    def prior(self, state: np.ndarray, image: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """Mean and log-std ``(E, nz)`` of ``p(z | s)``."""
        s, img = self._obs(state, image)
        mu, ls = self.model.prior_dist(s, img)
        return mu.numpy(), ls.numpy()

    def held_out_episodes(self, num_episodes: int) -> list[int]:
        """The episodes of its dataset (``num_episodes`` of them) that the model did not train on."""
        return sorted(set(range(num_episodes)) - set(self.meta["train_episodes"]))

    @torch.no_grad()
    def posterior_skill(self, states: np.ndarray, actions: np.ndarray, image: Optional[np.ndarray] = None
                        ) -> np.ndarray:
        """The posterior's mean skill ``(nz,)`` for one segment of a demonstration: its raw states
        ``(k, d)``, actions ``(k, a)`` and, for a model that reads views, its stacked views
        ``(k, H, W, C)``; no decision point inside (beta all 0: a segment that H or the data cut)."""
        s, img = self._obs(states, image)
        feats = self.model.dec_obs(s, img)[None]
        beta = torch.zeros(1, len(actions)) if self.model.termination else None
        mu, _ = self.model.posterior(feats, torch.as_tensor(np.asarray(actions, np.float32))[None], beta,
                                     torch.tensor([len(actions)]))
        return mu[0].numpy()

    @torch.no_grad()
    def act(self, z: np.ndarray, state: np.ndarray, image: Optional[np.ndarray] = None
            ) -> tuple[np.ndarray, np.ndarray]:
        """Actions ``(E, a)`` and termination probabilities ``(E,)`` (zeros in SPiRL mode)."""
        s, img = self._obs(state, image)
        a, logit = self.model.decode(torch.as_tensor(np.asarray(z, np.float32)), s, img)
        p = torch.sigmoid(logit).numpy() if logit is not None else np.zeros(len(s), np.float32)
        return a.numpy(), p


@torch.no_grad()
def freeze_convs(model: SkillModel, data: SkillData, chunk: int = 2048) -> None:
    """Freeze the model's conv stacks and hand ``data`` every row's conv outputs, computed in one
    pass over the dataset's stacked views: batches then carry those instead of images."""
    model.freeze_convs()
    same = all(torch.equal(a, b) for a, b in zip(model.dec_obs.conv_parameters(), model.prior_obs.conv_parameters()))
    n = len(data.states)
    dec, prior = [], []
    for lo in range(0, n, chunk):
        views = frames_to_nchw(data.frames(np.arange(lo, min(n, lo + chunk))))  # as SkillData.batch makes them
        dec.append(model.dec_obs.conv(views).numpy())
        if not same:
            prior.append(model.prior_obs.conv(views).numpy())
    dec = np.concatenate(dec)
    data.set_conv_features(dec, dec if same else np.concatenate(prior))


def novelty_convs(run: str | Path, image_shape: tuple[int, int, int]) -> dict[str, torch.Tensor]:
    """The conv stack of the ICM in novelty run ``run``, as a state_dict for
    :meth:`SkillModel.load_convs`; a clear error when its ICM reads no views or other ones."""
    nov = NoveltyModel.load(run)
    conv = getattr(nov.icm.encoder, "conv", None)
    if conv is None:
        raise ValueError(f"view_convs: the novelty model of {run} reads no views (its obs: {nov.cfg.obs})")
    shape = nov.meta.get("dims", {}).get("image_shape")
    if shape is not None and tuple(shape) != tuple(image_shape):
        raise ValueError(f"view_convs: the novelty model of {run} reads views of shape {tuple(shape)}, this fit's are "
                         f"{tuple(image_shape)}")
    return conv.state_dict()


def precision_recall_f1(pred: np.ndarray, true: np.ndarray) -> tuple[float, float, float]:
    """Precision, recall and F1 of boolean termination predictions (0 where undefined)."""
    tp = float((pred & true).sum())
    p = tp / max(1.0, float(pred.sum()))
    r = tp / max(1.0, float(true.sum()))
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


def resolve_model_config(cfg: SkillFitConfig, ds: TrajectoryDataset) -> tuple[SkillModelConfig, str]:
    """The skill model's config as this fit runs it: alpha from the preset (the dataset's family
    unless set; a value the user set is kept) and the precision resolved for this CPU. Returns it
    and a line for the run's log saying where the preset came from."""
    model_cfg = dataclasses.replace(cfg.model)
    preset, how = cfg.preset, "set"
    if preset == "auto":
        preset, how = dataset_family(ds.attrs, "images" in ds)
    require_choice(preset, "preset", ("auto", "none", *FAMILIES))
    if model_cfg.alpha is None:
        model_cfg.alpha = FAMILIES[preset].alpha if preset != "none" else DEFAULT_ALPHA
    model_cfg.precision = resolve_precision(model_cfg.precision)  # the run folder says which was used
    if model_cfg.precision == "bf16" and not bf16_lstm_runs():
        raise ValueError("precision=bf16: this CPU's oneDNN cannot run the skill model's LSTM in bfloat16 (it needs "
                         "AVX-512); use precision=fp32 or auto")
    return model_cfg, f"preset {preset} ({how}): alpha {model_cfg.alpha:g}"


def build_model(cfg: SkillFitConfig, model_cfg: SkillModelConfig, data: SkillData,
                image_shape: Optional[tuple[int, int, int]]) -> SkillModel:
    """The model to fit, its view encoders' convolutions taken from a novelty run where
    ``view_convs`` names one."""
    model = SkillModel(model_cfg, data.states.shape[1], data.actions.shape[1], termination=cfg.mode == "nbdi",
                       image_shape=image_shape)
    if cfg.view_convs:
        if image_shape is None:
            raise ValueError("view_convs: this fit reads no views (obs: state)")
        try:
            model.load_convs(novelty_convs(cfg.view_convs, image_shape))
        except RuntimeError as exc:  # other conv sizes: load_state_dict's size mismatch
            raise ValueError(f"view_convs: the conv stack of {cfg.view_convs} differs from this model's "
                             f"(conv_channels {list(model_cfg.conv_channels)}, kernel 4): {str(exc).splitlines()[-1]}"
                             ) from None
    return model


@torch.no_grad()
def held_out_figures(model: SkillModel, data: SkillData, val_seg: Segments, h: int) -> dict[str, float]:
    """The held-out losses of ``model`` on the segments ``val_seg`` (posterior means, no sampling):
    loss terms per segment, action MSE per valid step, the prior's NLL of the posterior mean, the
    skill loss (less termination) and the termination head's precision / recall / F1."""
    if len(val_seg[0]) == 0:
        return {}
    model.eval()
    sums = {"loss": 0.0, "rec": 0.0, "kl": 0.0, "prior": 0.0, "action_mse": 0.0, "prior_nll": 0.0}
    preds, trues = [], []
    n_seg, n_steps = 0, 0
    for lo in range(0, len(val_seg[0]), 512):
        b = data.batch(*(a[lo:lo + 512] for a in val_seg), h)
        out = model.losses(b, sample=False)
        m = b["mask"]
        nb, nv = len(b["lengths"]), int(m.sum())
        for k in ("loss", "rec", "kl", "prior"):
            sums[k] += float(out[k]) * nb
        sums["action_mse"] += float((((out["pred_action"] - b["action"]) ** 2).mean(-1) * m).sum())
        mu_q, mu_p, ls_p = out["mu_q"], out["mu_p"], out["logstd_p"]
        nll = (0.5 * ((mu_q - mu_p) / ls_p.exp()) ** 2 + ls_p + 0.5 * math.log(2 * math.pi)).sum(-1)
        sums["prior_nll"] += float(nll.sum())
        if model.termination:
            preds.append((torch.sigmoid(out["termination_logits"]) > 0.5)[m].numpy())
            trues.append((b["beta"] > 0.5)[m].numpy())
        n_seg += nb
        n_steps += nv
    model.train()
    res = {k: sums[k] / n_seg for k in ("loss", "rec", "kl", "prior", "prior_nll")}
    res["skill_loss"] = res["rec"] + model.cfg.alpha * res["kl"] + res["prior"]  # the loss less termination
    res["action_mse"] = sums["action_mse"] / max(1, n_steps)
    if preds:
        p, r, f = precision_recall_f1(np.concatenate(preds), np.concatenate(trues))
        res.update(termination_precision=p, termination_recall=r, termination_f1=f)
    return res


@dataclass
class _Fit:
    """What a fit's steps share: the model and its optimiser, the data, the run folder, the state
    that a checkpoint carries (epoch, best held-out score, elapsed time) and the sampling stream."""
    cfg: SkillFitConfig
    model: SkillModel
    opt: torch.optim.Optimizer
    data: SkillData
    normaliser: Normaliser
    train_seg: Segments
    val_seg: Segments
    h: int
    run: Any
    meta: dict
    rng: np.random.Generator
    steps_per_epoch: int
    state: dict = field(default_factory=lambda: {"epoch": 0, "best_val": math.inf})

    def save(self, path: Path, with_opt: bool) -> None:
        obj = {"model": self.model.state_dict(), "model_cfg": dataclasses.asdict(self.model.cfg),
               "normaliser": self.normaliser.state_dict(), "meta": self.meta}
        if with_opt:
            obj.update(opt=self.opt.state_dict(), state=self.state, rng=self.rng.bit_generator.state,
                       torch_rng=torch.get_rng_state())
        with atomic_path(path, suffix=".pt") as tmp:
            torch.save(obj, tmp)

    def resume_from(self, path: Path) -> None:
        ck = load_checkpoint(path)
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["opt"])
        self.state = ck["state"]
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        self.run.log(f"resumed after epoch {self.state['epoch']}")


def train_epoch(fit: _Fit, freeze_at: Optional[int], bar: Any) -> dict[str, float]:
    """One epoch of gradient steps on random training segments (freezing the convolutions at step
    ``freeze_at``); the training losses summed over its steps."""
    model, data, cfg = fit.model, fit.data, fit.cfg
    sums = {"loss": 0.0, "rec": 0.0, "kl": 0.0, "prior": 0.0, "termination": 0.0}
    n_tr = len(fit.train_seg[0])
    for i in range(fit.steps_per_epoch):
        step = fit.state["epoch"] * fit.steps_per_epoch + i
        if freeze_at is not None and not model.convs_frozen and step >= freeze_at:
            t_freeze = time.perf_counter()
            freeze_convs(model, data)
            fit.run.log(f"step {step}: convolutions frozen, training on their cached outputs for {len(data.states)} "
                        f"rows ({time.perf_counter() - t_freeze:.1f} s)")
        pick = fit.rng.integers(0, n_tr, cfg.batch_size)
        out = model.losses(data.batch(*(a[pick] for a in fit.train_seg), fit.h))
        fit.opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        fit.opt.step()
        for k in sums:
            if k in out:
                sums[k] += out[k].item()
        bar.update(1)
    return sums


def end_epoch(fit: _Fit, sums: dict[str, float], t0: float) -> dict:
    """An epoch's metrics row (training means, held-out figures, elapsed time) and its checkpoints:
    ``last.pt`` always, ``best.pt`` by the ``checkpoint`` rule."""
    fit.state["epoch"] += 1
    val = held_out_figures(fit.model, fit.data, fit.val_seg, fit.h)
    row = {"epoch": fit.state["epoch"], "step": fit.state["epoch"] * fit.steps_per_epoch}
    row.update({f"train_{k}": v / fit.steps_per_epoch for k, v in sums.items()})
    for k in ("loss", "skill_loss", "rec", "kl", "prior", "action_mse", "prior_nll", "termination_precision",
              "termination_recall", "termination_f1"):
        row[f"val_{k}"] = val.get(k, float("nan"))
    row["elapsed_s"] = fit.state["elapsed_s"] = time.perf_counter() - t0
    fit.run.log_metrics(row)
    # checkpoint "loss": the best held-out loss of the skills (reconstruction and KLs), so that a
    # separate termination head does not pick the skills' epoch; with the logit on the decoder
    # (termination_head shared / detached) its loss is part of the skills'
    separate = fit.model.termination_net is not None
    score = val.get("skill_loss" if separate else "loss", row["train_loss"])
    checkpoints = fit.run.path / "checkpoints"
    if fit.cfg.checkpoint == "last" or score < fit.state["best_val"]:
        fit.state["best_val"], fit.state["kept_row"] = score, row
        fit.save(checkpoints / "best.pt", with_opt=False)
        forget_calibration(fit.run.path)  # a gain fitted on the previous best is not this one's
    fit.save(checkpoints / "last.pt", with_opt=True)
    return {"val": f"{score:.3f}", "f1": f"{val.get('termination_f1', float('nan')):.2f}"}


def termination_phase(fit: _Fit) -> None:
    """The head phase (nbdi.skills.termination.retrain_head) on the model ``best.pt`` keeps: its
    new head goes into ``best.pt``, the held-out figures after it into the kept row, and the phase
    is marked done for this epoch in ``last.pt`` (a resume of the finished fit does not run it again;
    one that trains more epochs does, on its new kept model)."""
    checkpoints = fit.run.path / "checkpoints"
    fit.model.load_state_dict(load_checkpoint(checkpoints / "best.pt")["model"])
    before = fit.state["kept_row"].get("val_termination_f1", math.nan)
    t = time.perf_counter()
    info = retrain_head(fit.model, fit.data, fit.train_seg, fit.h, steps=fit.cfg.termination_steps,
                        segments=fit.cfg.termination_segments, z=fit.cfg.termination_z,
                        seed=derive_seed(fit.cfg.seed, "termination-head"))
    if info is None:
        fit.run.log("termination phase: none (the termination logit is on the decoder: "
                    f"termination_head {fit.model.cfg.termination_head})")
        fit.state["termination_phase"] = {"steps": 0, "after_epoch": fit.state["epoch"]}
    else:
        val = held_out_figures(fit.model, fit.data, fit.val_seg, fit.h)
        for k in ("termination_precision", "termination_recall", "termination_f1"):
            fit.state["kept_row"][f"val_{k}"] = val.get(k, math.nan)
        info.update(f1_before=before, f1_after=val.get("termination_f1", math.nan),
                    seconds=time.perf_counter() - t, after_epoch=fit.state["epoch"])
        fit.run.log(f"termination phase: a fresh head, {info['steps']} steps on the frozen inputs ({info['z']} z) of "
                    f"{info['rows']} training steps ({100 * info['positives']:.1f} % positives); held-out F1 "
                    f"{before:.3f} -> {info['f1_after']:.3f} ({info['seconds']:.0f} s)")
        fit.state["termination_phase"] = info
        fit.save(checkpoints / "best.pt", with_opt=False)
    last = load_checkpoint(checkpoints / "last.pt")
    last["state"] = {**last["state"], "termination_phase": fit.state["termination_phase"],
                     "kept_row": fit.state["kept_row"]}
    with atomic_path(checkpoints / "last.pt", suffix=".pt") as tmp:
        torch.save(last, tmp)


def fit_summary(fit: _Fit, t0: float) -> dict:
    """The loss curves' plot and the summary of the fit: the held-out figures of the epoch that
    ``best.pt`` keeps (the model RL loads), not the last epoch's."""
    cfg, rows = fit.cfg, read_metrics(fit.run.path)
    if rows:
        ep = [int(r["epoch"]) for r in rows]
        keys = ["train_loss", "val_loss", "val_action_mse", "val_prior_nll"]
        keys += ["val_termination_f1"] if cfg.mode == "nbdi" else []
        plot_curves(fit.run.path / "plots" / "loss.png", ep, {k: [float(r[k]) for r in rows] for k in keys},
                    xlabel="epoch", title=f"skill model ({cfg.mode})")
    kept = fit.state.get("kept_row") or (rows[-1] if rows else {})  # (a run checkpointed before kept_row existed)
    summary = {"mode": cfg.mode, "horizon": fit.h, "epochs": fit.state["epoch"], "steps_per_epoch": fit.steps_per_epoch,
               "train_segments": int(len(fit.train_seg[0])), "val_segments": int(len(fit.val_seg[0])),
               "checkpoint": cfg.checkpoint, "kept_epoch": int(kept["epoch"]) if "epoch" in kept else None,
               "best_val_loss": fit.state["best_val"], "seconds": time.perf_counter() - t0}
    for k in ("val_action_mse", "val_termination_precision", "val_termination_recall", "val_termination_f1",
              "val_kl", "val_prior_nll"):
        if k in kept and math.isfinite(float(kept[k])):  # spirl mode has no termination metrics
            summary[k] = float(kept[k])
    if fit.state.get("termination_phase"):
        summary["termination_phase"] = fit.state["termination_phase"]
    return summary


def fit_skills(cfg: SkillFitConfig, run_dir: str | Path, *, resume: bool = False, overwrite: bool = False,
               progress: bool = True) -> dict:
    """Fit the skill model of ``cfg`` into the run folder ``run_dir`` (SPEC stage 4): segments of the
    training episodes (NBDI's end at decision points), epochs of random batches, held-out figures
    and checkpoints after each; ``resume`` continues a stopped fit exactly. Returns the summary."""
    reuse_large_allocations()  # the steps' large tensors reuse their pages (nbdi/memory.py)
    require_choice(cfg.mode, "mode", MODES)
    require_choice(cfg.obs, "obs", ("state", "both", "auto"))
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    h = horizon(cfg)
    ds = load_dataset(cfg.data)
    model_cfg, preset_line = resolve_model_config(cfg, ds)
    obs_kind = cfg.obs if cfg.obs != "auto" else ("both" if "images" in ds else "state")
    use_images = obs_kind == "both"
    # the data: the training episodes' normaliser, every row in memory, the segments of each split
    rng = seed_everything(cfg.seed)
    train_eps, val_eps = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)
    obs_all = np.asarray(ds["observations"][...], np.float32).reshape(ds.num_transitions, -1)
    normaliser = Normaliser.fit(obs_all[np.isin(ds.episode_ids(), train_eps)])
    data = SkillData(ds, normaliser=normaliser, use_images=use_images, frame_stack=cfg.frame_stack)
    train_seg, val_seg = split_segments(cfg, ds, h, train_eps)
    image_shape = None
    if use_images:
        hh, ww, cc = ds.step_shape("images")
        image_shape = (hh, ww, cc * cfg.frame_stack)
    model = build_model(cfg, model_cfg, data, image_shape)
    # training's noise (posterior samples) from a stream of its own: NBDI's extra weights drew more
    # numbers than SPiRL's, and SPiRL's run should not depend on that (the ladder's rung 2, tested)
    torch.manual_seed(derive_seed(cfg.seed, "skills-training-noise"))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, fused=True)  # fused: one kernel for all parameters
    run = Run(run_dir, dataclasses.replace(cfg, model=model_cfg, obs=obs_kind, max_skill_length=h), resume=resume,
              overwrite=overwrite)
    run.log(preset_line)
    for note in float32_conversions(ds):
        run.log(note)
    meta = {"state_dim": int(data.states.shape[1]), "action_dim": int(data.actions.shape[1]),
            "termination": cfg.mode == "nbdi", "image_shape": list(image_shape) if image_shape else None,
            "uses_images": use_images, "frame_stack": cfg.frame_stack, "horizon": h, "mode": cfg.mode,
            "data": str(cfg.data), "labels": str(cfg.labels), "train_episodes": train_eps.tolist(),
            "val_episodes": val_eps.tolist()}
    fit = _Fit(cfg, model, opt, data, normaliser, train_seg, val_seg, h, run, meta, rng,
               steps_per_epoch=cfg.steps_per_epoch or max(1, len(train_seg[0]) // cfg.batch_size))
    if resume and (run.path / "checkpoints" / "last.pt").exists():
        fit.resume_from(run.path / "checkpoints" / "last.pt")
    # the epochs: gradient steps, then the held-out figures and the checkpoints
    t0 = time.perf_counter() - fit.state.get("elapsed_s", 0.0)  # elapsed time carries over a resume
    model.train()
    bar = progress_bar(total=cfg.epochs * fit.steps_per_epoch, initial=fit.state["epoch"] * fit.steps_per_epoch,
                       desc=f"fitting skills ({cfg.mode})", unit="step", disable=not progress)
    freeze_at = (0 if cfg.view_convs else cfg.encoder_steps) if use_images else None
    while fit.state["epoch"] < cfg.epochs:
        bar.set_postfix(**end_epoch(fit, train_epoch(fit, freeze_at, bar), t0))
    bar.close()
    if cfg.mode == "nbdi" and cfg.termination_steps and \
            fit.state.get("termination_phase", {}).get("after_epoch") != fit.state["epoch"]:
        termination_phase(fit)
    summary = fit_summary(fit, t0)
    ds.close()
    if cfg.calibrate:
        summary["action_gain"] = [round(g, 4) for g in calibrate_run(run.path)["action_gain"]]
    run.log(f"done: {summary}")
    run.close()
    return summary


def calibrate_run(run: str | Path) -> dict:
    """Fit the action gain of the skill model in ``run`` on its held-out segments (the fit's own
    split) and write ``run/calibration.json`` atomically (:mod:`nbdi.skills.calibration`).
    Returns what it wrote."""

    run = Path(run)
    sk = LoadedSkills.load(run, calibrated=False)
    path = run / "config.yaml"
    if not path.exists():
        raise FileNotFoundError(f"{path}: not found (is {run} a run folder of `nbdi skills fit`?)")
    cfg = from_dict(SkillFitConfig, read_yaml_mapping(path, "skill fit config"), where=str(path))
    ds = load_dataset(cfg.data)
    try:
        train_eps, val_eps = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)
        if sorted(val_eps.tolist()) != sorted(sk.meta["val_episodes"]):
            raise ValueError(f"{run}: the held-out episodes of {cfg.data} differ from the fit's (was the dataset "
                             "rewritten?)")
        _, val_seg = split_segments(cfg, ds, sk.horizon, train_eps)
        if len(val_seg[0]) == 0:
            raise ValueError(f"{run}: no held-out segment to calibrate on (val_fraction {cfg.val_fraction})")
        data = SkillData(ds, normaliser=sk.normaliser, use_images=sk.uses_images, frame_stack=sk.frame_stack)
        decoded, recorded = held_out_actions(sk.model, data, val_seg, sk.horizon)
    finally:
        ds.close()
    gain, slope = action_gain(decoded, recorded)
    mse_raw = float(((decoded - recorded) ** 2).mean())
    mse_cal = float(((decoded * gain - recorded) ** 2).mean())
    out = {"action_gain": gain.tolist(), "slope": slope.tolist(), "checkpoint_sha256": checkpoint_digest(run),
           "held_out_steps": int(len(recorded)),
           "held_out_segments": int(len(val_seg[0])), "action_mse_raw": mse_raw, "action_mse_calibrated": mse_cal}
    write_json_atomic(run / CALIBRATION_FILE, out)
    return out
