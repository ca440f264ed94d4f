"""Training the state-action novelty module, and the runtime model that scores datasets.

``fit_novelty`` splits episodes into train/validation, trains the ICM with Adam (batch 150,
lr 1e-3) with early stopping on the validation loss, then (optionally) distils the state-novelty
network ``chi(s)``. The run folder holds ``checkpoints/last.pt`` (everything needed to resume:
weights, optimiser, step, RNG states, early-stopping counters) and ``checkpoints/best.pt``
(the weights with the lowest validation loss, which ``NoveltyModel.load`` reads).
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

from ..baselines.relative_novelty import relative_novelty_along
from ..checkpoints import load_checkpoint
from ..config import require_choice, require_ranges
from ..data import DatasetError, TrajectoryDataset, float32_conversions, load_dataset
from ..data.preprocess import Normaliser, split_episodes
from ..envs import dataset_family
from ..io import atomic_path
from ..memory import reuse_large_allocations
from ..plots import plot_curves
from ..progress import progress_bar
from ..runs import Run, best_checkpoint, read_metrics
from ..seeding import seed_everything
from .data import TransitionData, discrete_action_count, no_transitions
from .icm import ICM, ICMConfig, StateNovelty
from .labels import MEASURES

# relative_state: the window of Simsek & Barto's relative novelty of chi(s), in steps on each side
# (the length of a SPiRL skill: a window that spans one skill before and one after)
RELATIVE_LAG = 10

# paper appendix, forward-model width per environment family
PRESETS = {"maze": {"forward_hidden": 52}, "kitchen": {"forward_hidden": 120, "obs": "state"},
           "stacking": {"forward_hidden": 70}}


@dataclass
class NoveltyFitConfig:
    data: str = ""
    icm: ICMConfig = field(default_factory=ICMConfig)
    preset: str = "auto"  # auto | maze | kitchen | stacking | none: paper sizes per env family
    steps: int = 20_000  # at most; early stopping usually ends sooner
    batch_size: int = 150
    lr: float = 1e-3
    val_fraction: float = 0.1  # episodes held out
    eval_every: int = 250
    val_transitions: int = 4096
    patience: int = 8  # evaluations without improvement before stopping
    state_novelty_steps: int = 3000  # distillation steps for chi(s); 0 skips it
    seed: int = 0
    threads: int = 0  # torch threads; 0 keeps torch's default

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("steps", "batch_size", "eval_every", "val_transitions", "patience"),
                       at_least_zero=("state_novelty_steps", "threads"), positive_finite=("lr",),
                       fraction=("val_fraction",))


def resolve_icm_config(cfg: NoveltyFitConfig, ds: TrajectoryDataset) -> ICMConfig:
    icm = dataclasses.replace(cfg.icm)
    preset = cfg.preset
    if preset == "auto":
        preset, _ = dataset_family(ds.attrs, "images" in ds)
    if preset not in ("none", *PRESETS):
        raise ValueError(f"unknown preset '{cfg.preset}' (auto, none, {', '.join(PRESETS)})")
    if preset != "none":
        defaults = ICMConfig()
        for k, v in PRESETS[preset].items():
            if getattr(icm, k) == getattr(defaults, k):  # an explicit user value wins
                setattr(icm, k, v)
    require_choice(icm.obs, "icm.obs", ("state", "image", "both", "auto"))
    if icm.obs == "auto":
        icm.obs = "both" if "images" in ds else "state"
    return icm


class NoveltyModel:
    """A trained novelty module: ICM, optional chi(s) network, and the state normaliser."""

    def __init__(self, icm: ICM, normaliser: Normaliser, icm_cfg: ICMConfig,
                 state_net: Optional[StateNovelty] = None, meta: Optional[dict] = None):
        self.icm, self.normaliser, self.cfg, self.state_net = icm, normaliser, icm_cfg, state_net
        self.meta = dict(meta or {})
        self.icm.eval()
        if self.state_net is not None:
            self.state_net.eval()

    @property
    def use_images(self) -> bool:
        return self.cfg.obs in ("image", "both")

    @classmethod
    def load(cls, run: str | Path) -> "NoveltyModel":
        ckpt = load_checkpoint(best_checkpoint(run, "novelty model", "nbdi novelty fit"))
        icm_cfg = ICMConfig(**ckpt["icm_cfg"])
        dims = ckpt["dims"]
        icm = ICM(icm_cfg, dims["state_dim"], dims["action_dim"], discrete_actions=dims["discrete_actions"],
                  image_shape=tuple(dims["image_shape"]) if dims["image_shape"] else None)
        icm.load_state_dict(ckpt["icm"])
        state_net = None
        if ckpt.get("state_net") is not None:
            state_net = StateNovelty(icm_cfg, dims["state_dim"],
                                     tuple(dims["image_shape"]) if dims["image_shape"] else None)
            state_net.load_state_dict(ckpt["state_net"])
        return cls(icm, Normaliser.from_state_dict(ckpt["normaliser"]), icm_cfg, state_net, ckpt.get("meta"))

    def check_dataset(self, ds: TrajectoryDataset) -> None:
        dims = self.meta.get("dims", {})
        sd = int(np.prod(ds.step_shape("observations")))
        if dims and sd != dims["state_dim"]:
            raise DatasetError(f"observations have {sd} dims, the model was trained on {dims['state_dim']}",
                               path=ds.source, key="observations")
        if self.use_images:
            if "images" not in ds:
                raise DatasetError("the model uses image observations but the dataset has none",
                                   path=ds.source, key="images")
            shape = ds.step_shape("images")
            want = tuple(dims["image_shape"][:2]) if dims else shape[:2]
            if shape[:2] != want:
                raise DatasetError(f"views are {shape}, the model expects {want} x 3",
                                   path=ds.source, key="images")

    @torch.no_grad()
    def score(self, ds: TrajectoryDataset, measure: str = "state_action", batch: int = 4096,
              progress: bool = False, relative_lag: int = RELATIVE_LAG) -> np.ndarray:
        """Per-step novelty ``(N,)`` aligned with the dataset's rows; NaN where a step has no
        successor (the last step of an episode without a final observation). ``relative_state``:
        the relative novelty of chi(s) along each episode (mean chi(s) of the ``relative_lag``
        states after a step over that of the ``relative_lag`` before it; NaN where a window is
        incomplete), Simsek & Barto's measure with the distilled chi(s) in place of visit counts."""
        if measure == "relative_state":
            chi_s = self.score(ds, "state", batch, progress)
            out = np.full_like(chi_s, np.nan)
            for s0, n in zip(ds.starts.tolist(), ds.lengths.tolist()):
                out[s0:s0 + n] = relative_novelty_along(chi_s[s0:s0 + n], relative_lag)
            return out
        if measure not in MEASURES:
            raise ValueError(f"unknown measure '{measure}' (choose from {', '.join(MEASURES)})")
        if measure != "state_action" and self.state_net is None:
            raise DatasetError("this model has no state-novelty network chi(s) "
                               "(fit with state_novelty_steps > 0)")
        self.check_dataset(ds)
        data = TransitionData(ds, use_images=self.use_images, frame_stack=self.cfg.frame_stack,
                              normaliser=self.normaliser)
        out = np.full(data.n, np.nan, dtype=np.float64)
        rows = data.valid_rows()
        for lo in progress_bar(range(0, len(rows), batch), desc="scoring", unit="batch", disable=not progress):
            r = rows[lo:lo + batch]
            b = data.batch(r)
            chi_sa = self.icm.novelty(b["state"], b["action"], b["next_state"], b.get("image"), b.get("next_image"))
            if measure == "state_action":
                out[r] = chi_sa.numpy()
            else:
                chi_s = self.state_net.log_novelty(b["state"], b.get("image")).exp()
                out[r] = (chi_s if measure == "state" else chi_sa / chi_s).numpy()
        return out


    @torch.no_grad()
    def score_transitions(self, state: np.ndarray, action: np.ndarray, next_state: np.ndarray,
                          view: Optional[np.ndarray] = None, next_view: Optional[np.ndarray] = None) -> np.ndarray:
        """chi(s, a) of a batch of transitions as an environment gives them (raw states ``(B, d)``,
        the actions it executed, stacked views ``(B, H, W, 3 * frame_stack)`` for an image model):
        what ``nbdi rl`` scores while it acts (the intrinsic reward of ``sac-novelty``, the run-time
        termination of ``nbdi-notermdistr``)."""
        if self.use_images and (view is None or next_view is None):
            raise ValueError("this novelty model reads views; the environment gives none")
        s = torch.from_numpy(self.normaliser(np.asarray(state, np.float32).reshape(len(state), -1)))
        s2 = torch.from_numpy(self.normaliser(np.asarray(next_state, np.float32).reshape(len(next_state), -1)))
        a = torch.from_numpy(np.ascontiguousarray(action, dtype=np.float32).reshape(len(state), -1))
        img = torch.from_numpy(np.ascontiguousarray(view)) if self.use_images else None
        img2 = torch.from_numpy(np.ascontiguousarray(next_view)) if self.use_images else None
        return self.icm.novelty(s, a, s2, img, img2).numpy().astype(np.float64)


def _rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


@torch.no_grad()
def icm_held_out_losses(icm: ICM, data: TransitionData, val_rows: np.ndarray) -> dict[str, float]:
    """The ICM's losses (total, inverse, forward) on the held-out transitions ``val_rows``."""
    if len(val_rows) == 0:
        return {}
    icm.eval()
    tot = {"loss": 0.0, "inverse": 0.0, "forward": 0.0}
    for lo in range(0, len(val_rows), 1024):
        r = val_rows[lo:lo + 1024]
        b = data.batch(r)
        ls = icm.losses(b["state"], b["action"], b["next_state"], b.get("image"), b.get("next_image"))
        for k in tot:
            tot[k] += float(ls[k]) * len(r)
    icm.train()
    return {k: v / len(val_rows) for k, v in tot.items()}


@dataclass
class _NoveltyFit:
    """What the fit's phases share: the ICM (and the chi(s) net) with their optimisers, the data and
    its splits, the run folder, and the state a checkpoint carries (step, phase, best held-out loss,
    patience, the best ICM's weights, the sampling stream)."""
    cfg: NoveltyFitConfig
    icm_cfg: ICMConfig
    icm: ICM
    opt: torch.optim.Optimizer
    state_net: Optional[StateNovelty]
    state_opt: Optional[torch.optim.Optimizer]
    data: TransitionData
    normaliser: Normaliser
    train_rows: np.ndarray
    val_rows: np.ndarray
    run: Any
    dims: dict
    meta: dict
    rng: np.random.Generator
    state: dict = field(default_factory=lambda: {"step": 0, "phase": "icm", "best_val": math.inf, "bad_evals": 0,
                                                 "state_step": 0, "stopped_early": False})
    best_icm: dict = field(default_factory=dict)

    def save_last(self) -> None:
        with atomic_path(self.run.path / "checkpoints" / "last.pt", suffix=".pt") as tmp:
            torch.save({"icm": self.icm.state_dict(), "opt": self.opt.state_dict(), "best_icm": self.best_icm,
                        "state_net": self.state_net.state_dict() if self.state_net is not None else None,
                        "state_opt": self.state_opt.state_dict() if self.state_opt is not None else None,
                        "state": self.state, "rng": _rng_state(self.rng), "torch_rng": torch.get_rng_state()}, tmp)

    def save_best(self) -> None:
        done = self.state_net is not None and self.state["phase"] == "done"
        with atomic_path(self.run.path / "checkpoints" / "best.pt", suffix=".pt") as tmp:
            torch.save({"icm": self.best_icm, "icm_cfg": dataclasses.asdict(self.icm_cfg), "dims": self.dims,
                        "normaliser": self.normaliser.state_dict(),
                        "state_net": self.state_net.state_dict() if done else None, "meta": self.meta}, tmp)

    def resume_from(self, path: Path) -> None:
        ck = load_checkpoint(path)
        self.icm.load_state_dict(ck["icm"])
        self.opt.load_state_dict(ck["opt"])
        self.best_icm = ck["best_icm"]
        if self.state_net is not None and ck.get("state_net") is not None:
            self.state_net.load_state_dict(ck["state_net"])
            self.state_opt.load_state_dict(ck["state_opt"])
        self.state = {"stopped_early": False, **ck["state"]}
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        if self.state["step"] < self.cfg.steps and not self.state["stopped_early"] and self.state["phase"] != "icm":
            # a finished run resumed with a larger step budget: train the ICM on, then redo chi(s)
            self.state["phase"], self.state["state_step"] = "icm", 0
        self.run.log(f"resumed at step {self.state['step']} (phase {self.state['phase']})")

    def batch(self) -> dict:
        return self.data.batch(self.train_rows[self.rng.integers(0, len(self.train_rows), self.cfg.batch_size)])


def train_icm(fit: _NoveltyFit, t0: float, progress: bool) -> None:
    """Phase 1: the ICM's inverse and forward losses on random training transitions, evaluated on
    the held-out ones every ``eval_every`` steps; the best evaluation's weights are kept, and the
    phase stops early after ``patience`` evaluations without improvement."""
    cfg, icm, state = fit.cfg, fit.icm, fit.state
    bar = progress_bar(total=cfg.steps, initial=state["step"], desc="fitting ICM", unit="step", disable=not progress)
    run_loss, n_run = {"loss": 0.0, "inverse": 0.0, "forward": 0.0}, 0
    while state["step"] < cfg.steps:
        b = fit.batch()
        ls = icm.losses(b["state"], b["action"], b["next_state"], b.get("image"), b.get("next_image"))
        fit.opt.zero_grad(set_to_none=True)
        ls["loss"].backward()
        fit.opt.step()
        for k in run_loss:
            run_loss[k] += ls[k].item()
        n_run += 1
        state["step"] += 1
        bar.update(1)
        if state["step"] % cfg.eval_every == 0 or state["step"] == cfg.steps:
            val = icm_held_out_losses(icm, fit.data, fit.val_rows)
            row = {"phase": "icm", "step": state["step"],
                   "train_loss": run_loss["loss"] / n_run, "train_inverse": run_loss["inverse"] / n_run,
                   "train_forward": run_loss["forward"] / n_run,
                   "val_loss": val.get("loss", float("nan")), "val_inverse": val.get("inverse", float("nan")),
                   "val_forward": val.get("forward", float("nan")), "elapsed_s": time.perf_counter() - t0}
            state["elapsed_s"] = row["elapsed_s"]
            fit.run.log_metrics(row)
            run_loss, n_run = {k: 0.0 for k in run_loss}, 0
            score = val.get("loss", row["train_loss"])
            if score < state["best_val"] - 1e-6:
                state["best_val"], state["bad_evals"] = score, 0
                fit.best_icm = {k: v.clone() for k, v in icm.state_dict().items()}
                fit.save_best()
            else:
                state["bad_evals"] += 1
            bar.set_postfix(val=f"{score:.4f}", best=f"{state['best_val']:.4f}")
            fit.save_last()
            if state["bad_evals"] >= cfg.patience:
                state["stopped_early"] = True
                fit.save_last()
                fit.run.log(f"early stop at step {state['step']}: no improvement in {cfg.patience} evaluations")
                break
    bar.close()
    icm.load_state_dict(fit.best_icm)
    state["phase"] = "state" if fit.state_net is not None else "done"
    fit.save_last()
    fit.save_best()


def distil_state_novelty(fit: _NoveltyFit, t0: float, progress: bool) -> None:
    """Phase 2: chi(s), a net regressing log chi(s, a) of the best ICM from the state alone."""
    cfg, state, state_net = fit.cfg, fit.state, fit.state_net
    bar = progress_bar(total=cfg.state_novelty_steps, initial=state["state_step"], desc="fitting chi(s)",
                       unit="step", disable=not progress)
    state_net.train()
    running, n_run = 0.0, 0
    while state["state_step"] < cfg.state_novelty_steps:
        b = fit.batch()
        target = fit.icm.novelty(b["state"], b["action"], b["next_state"], b.get("image"), b.get("next_image"))
        pred = state_net.log_novelty(b["state"], b.get("image"))
        loss = torch.nn.functional.mse_loss(pred, torch.log(target + 1e-8))
        fit.state_opt.zero_grad(set_to_none=True)
        loss.backward()
        fit.state_opt.step()
        running += loss.item()
        n_run += 1
        state["state_step"] += 1
        bar.update(1)
        if state["state_step"] % cfg.eval_every == 0 or state["state_step"] == cfg.state_novelty_steps:
            fit.run.log_metrics({"phase": "state_novelty", "step": state["state_step"], "train_loss": running / n_run,
                                 "train_inverse": float("nan"), "train_forward": float("nan"),
                                 "val_loss": float("nan"), "val_inverse": float("nan"), "val_forward": float("nan"),
                                 "elapsed_s": time.perf_counter() - t0})
            running, n_run = 0.0, 0
            fit.save_last()
    bar.close()
    state["phase"] = "done"
    fit.save_last()
    fit.save_best()


def novelty_summary(fit: _NoveltyFit, train_eps: np.ndarray, val_eps: np.ndarray, t0: float) -> dict:
    """The ICM's loss curves (plots/loss.png) and the fit's summary."""
    rows = [r for r in read_metrics(fit.run.path) if r["phase"] == "icm"]
    if rows:
        plot_curves(fit.run.path / "plots" / "loss.png", [int(r["step"]) for r in rows],
                    {"train loss": [float(r["train_loss"]) for r in rows],
                     "validation loss": [float(r["val_loss"]) for r in rows],
                     "validation inverse": [float(r["val_inverse"]) for r in rows],
                     "validation forward": [float(r["val_forward"]) for r in rows]},
                    xlabel="step", title="ICM losses", logy=True)
    return {"steps": fit.state["step"], "best_val_loss": fit.state["best_val"], "obs": fit.icm_cfg.obs,
            "train_episodes": len(train_eps), "val_episodes": len(val_eps),
            "train_transitions": int(len(fit.train_rows)), "seconds": time.perf_counter() - t0,
            "state_novelty": fit.state_net is not None}


def fit_novelty(cfg: NoveltyFitConfig, run_dir: str | Path, *, resume: bool = False, overwrite: bool = False,
                progress: bool = True) -> dict:
    """Fit the novelty module of ``cfg`` into the run folder ``run_dir`` (SPEC stage 2): the ICM on
    the training episodes' transitions with early stopping on the held-out ones, then (with
    ``state_novelty_steps``) chi(s) distilled from it; ``resume`` continues a stopped fit exactly."""
    reuse_large_allocations()  # the steps' large tensors reuse their pages (nbdi/memory.py)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    ds = load_dataset(cfg.data)
    if ds.num_episodes < 2 and cfg.val_fraction > 0:
        raise DatasetError("needs at least 2 episodes for a train/validation split", path=cfg.data)
    icm_cfg = resolve_icm_config(cfg, ds)
    use_images = icm_cfg.obs in ("image", "both")
    # the data: the training episodes' normaliser, the valid (s, a, s') rows of each split
    rng = seed_everything(cfg.seed)
    train_eps, val_eps = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)
    obs_all = np.asarray(ds["observations"][...], dtype=np.float32).reshape(ds.num_transitions, -1)
    normaliser = Normaliser.fit(obs_all[np.isin(ds.episode_ids(), train_eps)])
    data = TransitionData(ds, use_images=use_images, frame_stack=icm_cfg.frame_stack, normaliser=normaliser)
    train_rows, val_rows = data.valid_rows(train_eps), data.valid_rows(val_eps)
    if len(train_rows) == 0:
        raise no_transitions(ds, train_eps, "training episodes")
    if len(val_rows) > cfg.val_transitions:
        val_rows = np.sort(np.random.default_rng(cfg.seed + 1).choice(val_rows, cfg.val_transitions, replace=False))
    # the networks
    n_discrete = discrete_action_count(np.asarray(ds["actions"][...]))
    image_shape = None
    if use_images:
        h, w, c = ds.step_shape("images")
        image_shape = (h, w, c * icm_cfg.frame_stack)
    dims = {"state_dim": int(data.states.shape[1]), "action_dim": int(data.actions.shape[1]),
            "discrete_actions": n_discrete, "image_shape": list(image_shape) if image_shape else None}
    icm = ICM(icm_cfg, dims["state_dim"], dims["action_dim"], discrete_actions=n_discrete, image_shape=image_shape)
    opt = torch.optim.Adam(icm.parameters(), lr=cfg.lr, betas=(0.9, 0.999))
    state_net = StateNovelty(icm_cfg, dims["state_dim"], image_shape) if cfg.state_novelty_steps > 0 else None
    state_opt = torch.optim.Adam(state_net.parameters(), lr=cfg.lr) if state_net is not None else None
    run = Run(run_dir, dataclasses.replace(cfg, icm=icm_cfg), resume=resume, overwrite=overwrite)
    for note in float32_conversions(ds, ("observations",) if n_discrete else ("observations", "actions")):
        run.log(note)
    meta = {"dims": dims, "train_episodes": train_eps.tolist(), "val_episodes": val_eps.tolist(),
            "data": str(cfg.data)}
    fit = _NoveltyFit(cfg, icm_cfg, icm, opt, state_net, state_opt, data, normaliser, train_rows, val_rows, run, dims,
                      meta, rng, best_icm={k: v.clone() for k, v in icm.state_dict().items()})
    if resume and (run.path / "checkpoints" / "last.pt").exists():
        fit.resume_from(run.path / "checkpoints" / "last.pt")
    # the phases: the ICM, then chi(s)
    t0 = time.perf_counter() - fit.state.get("elapsed_s", 0.0)  # elapsed time carries over a resume
    icm.train()
    if fit.state["phase"] == "icm":
        train_icm(fit, t0, progress)
    icm.load_state_dict(fit.best_icm)
    icm.eval()
    if fit.state["phase"] == "state":
        distil_state_novelty(fit, t0, progress)
    summary = novelty_summary(fit, train_eps, val_eps, t0)
    run.log(f"done: {summary}")
    run.close()
    ds.close()
    return summary
