"""``nbdi rl``: flat SAC or skill-space SAC (SPiRL / NBDI skills) on a Gymnasium environment.

The loop, top to bottom: ``E`` environments in lock-step; every environment that needs a choice
gets one (flat SAC before ``learning_starts``: uniform random actions; skill SAC: the policy,
which starts as a copy of the prior); one lock-step; finished choices go to the replay buffer;
``updates_per_choice`` gradient updates per stored transition once ``learning_starts`` env steps
are done. Every ``log_interval`` env steps a row goes to ``metrics.csv`` (and TensorBoard,
``RUN/tb``); every ``eval_interval`` the policy is evaluated on fresh episodes (its mean choices
and, by default, sampled ones on the same episodes);
every ``checkpoint_interval`` the learner, the replay buffer and all RNG states are saved, so a
run killed at any moment and restarted with ``--resume`` continues from the last checkpoint and
ends at the same env-step count with the same metric rows. Episodes in flight at the checkpoint
are restarted (an environment's state cannot be saved in general), so the numbers after the
checkpoint differ from an uninterrupted run's.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Optional

import numpy as np
import torch

from ..checkpoints import load_checkpoint
from ..config import positive, require, require_choice, require_ranges
from ..defaults import SKILL_LENGTH_TABLE
from ..envs import env_family, sac_reads_views
from ..io import atomic_path
from ..memory import reuse_large_allocations
from ..methods import METHODS, Method, get_method
from ..plots import plot_curves
from ..precision import resolve_precision
from ..progress import progress_bar
from ..runs import Run, metric_float, read_metrics
from ..seeding import derive_seed, seed_everything
from ..tensorboard import ScalarWriter
from .collector import EnvBatch, SMDPCollector, TransitionNovelty, split_obs
from .executor import RolloutPolicy, check_backend, make_skill_executor
from .replay import ReplayBuffer
from .sac import SAC, SACConfig
from .sac_updates import make_update, resolve_update

if TYPE_CHECKING:
    import gymnasium as gym

    from ..skills.model import SkillModel
    from ..skills.train import LoadedSkills
    from .networks import GaussianActor

@dataclass
class RLConfig:
    env: str = "nbdi/Maze40-v0"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    # a name of the method registry (nbdi.methods: sac, sac-novelty, spirl, spirl-fixed-K, nbdi and
    # its variants): flat SAC, or skill SAC on a skill model of the method's mode
    method: str = "nbdi"
    skills: str = ""  # skill run folder from `nbdi skills fit` (skill methods)
    # the novelty module, for the methods that use it while acting (sac-novelty: an intrinsic
    # reward; nbdi-notermdistr: it ends the skills): a `nbdi novelty fit` run, and the labels.h5 of
    # `nbdi novelty label` whose decision-point threshold applies (or novelty_threshold, absolute)
    novelty: str = ""
    labels: str = ""
    offline: str = ""  # bc-sac / iql-sac: the run of `nbdi offline fit` (the policy SAC starts from)
    novelty_threshold: Optional[float] = None
    # sac-novelty: reward + intrinsic_scale * min(chi / threshold, intrinsic_cap) per step, chi in
    # units of the demonstrations' decision-point threshold. Random actions on the 40x40 maze score
    # 0.8 / 1.3 / 1.5 / 2.2 thresholds (10th / 50th / 90th / 99th percentile; docs/rl.md), so 0.01
    # makes novel transitions over SAC's effective horizon (100 steps) worth about the task's one
    # sparse reward; the cap keeps the ICM's extrapolation far from the data from swamping it
    intrinsic_scale: float = 0.01
    intrinsic_cap: float = 10.0
    steps: int = 300_000  # env steps
    envs: int = 8
    seed: int = 0
    sac: SACConfig = field(default_factory=SACConfig)
    learning_starts: int = 5_000  # env steps before the first update
    updates_per_choice: float = 1.0  # gradient updates per stored transition (choice)
    buffer_size: int = 1_000_000
    sample_termination: bool = False  # Bernoulli termination instead of p > 0.5
    # the termination head is ignored until a skill has run this many steps. 1 (the SPEC): a skill
    # may end after one step, and NBDI's head fires again and again on states near decision points,
    # chaining one-step decisions each discounted by gamma ** 1 ~ 0.999 (docs/results/kitchen/kitchen.md)
    min_skill_length: int = 1
    log_interval: int = 10_000
    eval_interval: int = 50_000
    eval_episodes: int = 8
    # the evaluation policy: "mean" (deterministic: the policy's mean choice), "sample" (as in
    # training) or "both": eval_return / eval_success from the mean, eval_sample_return /
    # eval_sample_success from samples, on the same episodes. For NBDI skills the mean z can be
    # atypical of the posteriors the decoder was trained on, and its termination head then fires at
    # most steps (`nbdi skills probe --z mean`)
    eval_policy: str = "both"
    checkpoint_interval: int = 50_000
    threads: int = 0
    # the rollouts' forward passes (skill decoder, policy, prior): "torch" (exactly
    # SkillModel.decode), "onnxruntime" (faster decoder calls at 8 environments, docs/rl.md; equal up
    # to float rounding) or "auto" (onnxruntime where installed)
    executor: str = "auto"
    # 0: the environments step in this process; N: in N worker processes (physics-bound envs such as
    # the kitchen; the same numbers, nbdi.rl.env_workers; benchmarks/bench_env_workers.py)
    env_workers: int = 0
    # keep the replay buffer once the run has finished (a 300k-step image run's is ~300 MB). A
    # checkpoint mid-run always holds it (--resume needs it); a finished run needs it only to be
    # trained further
    keep_replay: bool = False

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("steps", "envs", "buffer_size", "log_interval", "eval_episodes",
                                           "min_skill_length"),
                       at_least_zero=("learning_starts", "eval_interval", "checkpoint_interval", "threads",
                                      "env_workers"),
                       positive_finite=("updates_per_choice",))
        require_choice(self.method, "method", METHODS)
        require(math.isfinite(self.intrinsic_scale) and self.intrinsic_scale >= 0, "intrinsic_scale",
                "a finite number >= 0", self.intrinsic_scale)
        require(positive(self.intrinsic_cap), "intrinsic_cap", "a positive finite number", self.intrinsic_cap)


def flat_executor(u: np.ndarray, state: np.ndarray, view: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return u, np.ones(len(u), np.float32)


def make_env_fn(cfg: RLConfig) -> Callable[[int], gym.Env]:
    import gymnasium as gym

    import nbdi.envs  # noqa: F401  (registers nbdi/...)

    def make(i: int):
        try:
            return gym.make(cfg.env, **cfg.env_kwargs)
        except gym.error.Error as exc:
            raise ValueError(f"environment '{cfg.env}': {exc}") from None
    return make


def check_skills_fit_env(skills: LoadedSkills, where: str, state0: np.ndarray, view0: Optional[np.ndarray],
                         action_dim: int) -> None:
    """A clear error when a skill model (:class:`~nbdi.skills.train.LoadedSkills`) and an
    environment's observation and action shapes do not match; ``where`` names both."""
    meta = skills.meta
    if meta["state_dim"] != state0.shape[-1]:
        raise ValueError(f"{where}: the skill model reads states of size {meta['state_dim']}, "
                         f"the environment gives {state0.shape[-1]}")
    if meta["action_dim"] != action_dim:
        raise ValueError(f"{where}: the skill model outputs {meta['action_dim']}-d actions, "
                         f"the environment takes {action_dim}-d")
    if skills.uses_images:
        if view0 is None:
            raise ValueError(f"{where}: the skill model reads views; the environment has no 'view'")
        if tuple(view0.shape) != tuple(meta["image_shape"]):
            raise ValueError(f"{where}: views of shape {tuple(meta['image_shape'])} expected, "
                             f"the environment gives {tuple(view0.shape)}")


def check_skills_fit_method(skills: LoadedSkills, where: str, spec: Method) -> None:
    """A clear error when a skill model is not the kind the method (a :class:`nbdi.methods.Method`)
    runs: its mode, and its length H where the method fixes one (``spirl-fixed-K``)."""
    mode = skills.meta.get("mode")
    if mode != spec.skill_mode:
        raise ValueError(f"{where}: a skill model of mode '{mode}'; method {spec.name} needs one trained with "
                         f"--mode {spec.skill_mode}")
    if spec.skill_length is not None and skills.horizon != spec.skill_length:
        raise ValueError(f"{where}: skills of length H = {skills.horizon}; method {spec.name} runs skills of "
                         f"length {spec.skill_length} (fit with --set max_skill_length={spec.skill_length})")


def _without_termination(executor: Callable) -> Callable:
    """The executor with its termination head ignored (a skill then runs for H steps)."""
    def run(u, state, view):
        actions, p_end = executor(u, state, view)
        return actions, np.zeros_like(p_end)
    return run


def method_skill_executor(model: SkillModel, spec: Method, backend: str = "auto") -> Callable:
    """How method ``spec`` executes the skills of ``model``: the decoder's actions, and its
    termination head's probability where the method ends skills by the head; a method that ends
    them at the horizon (``nbdi-fixed`` on an NBDI model, every SPiRL model) runs each for H steps."""
    executor = make_skill_executor(model, backend)
    if spec.termination == "horizon" and model.termination:
        return _without_termination(executor)
    return executor


def novelty_threshold(cfg: RLConfig) -> float:
    """The threshold a run-time novelty method uses: ``novelty_threshold``, or the one the labels
    file ``cfg.labels`` was made with (its summary's ``threshold``)."""
    if cfg.novelty_threshold is not None:
        return float(cfg.novelty_threshold)
    if not cfg.labels:
        raise ValueError(f"method {cfg.method} needs the decision-point threshold: --labels FILE (from `nbdi "
                         f"novelty label`) or --set novelty_threshold=X")
    from ..novelty.io import read_scores

    summary = read_scores(cfg.labels)[3] or {}
    if "threshold" not in summary:
        raise ValueError(f"{cfg.labels}: no 'threshold' in its summary (not a labels file of `nbdi novelty label`)")
    if summary.get("measure", "state_action") != "state_action":
        raise ValueError(f"{cfg.labels}: labels of the {summary['measure']} novelty; method {cfg.method} scores "
                         f"the state-action novelty chi(s, a), so its threshold must come from chi(s, a) labels")
    return float(summary["threshold"])


def transition_novelty(cfg: RLConfig, spec: Method, state0: np.ndarray,
                       view0: Optional[np.ndarray]) -> Optional[TransitionNovelty]:
    """The run-time novelty of a method that uses it (None for the others): the ICM of
    ``cfg.novelty`` on each transition taken, with the threshold of :func:`novelty_threshold`."""
    if not spec.uses_novelty_at_run_time:
        return None
    if not cfg.novelty:
        raise ValueError(f"method {cfg.method} needs --novelty RUN (a run of `nbdi novelty fit`)")
    from ..novelty.train import NoveltyModel

    model = NoveltyModel.load(cfg.novelty)
    dims = model.meta.get("dims", {})
    if dims and dims.get("state_dim") != state0.shape[-1]:
        raise ValueError(f"{cfg.novelty} on {cfg.env}: the novelty model reads states of size {dims['state_dim']}, "
                         f"the environment gives {state0.shape[-1]}")
    if model.use_images:
        if view0 is None:
            raise ValueError(f"{cfg.novelty} on {cfg.env}: the novelty model reads views; the environment has none")
        if dims.get("image_shape") and tuple(dims["image_shape"]) != tuple(view0.shape):
            raise ValueError(f"{cfg.novelty} on {cfg.env}: the novelty model reads views of shape "
                             f"{tuple(dims['image_shape'])}, the environment gives {tuple(view0.shape)}")
    return TransitionNovelty(model.score_transitions, novelty_threshold(cfg), end_skills=spec.termination == "novelty",
                             intrinsic_scale=cfg.intrinsic_scale if spec.intrinsic_novelty else 0.0,
                             intrinsic_cap=cfg.intrinsic_cap)


def offline_policy(cfg: RLConfig, spec: Method, state0: np.ndarray, view0: Optional[np.ndarray],
                   action_dim: int) -> Optional[GaussianActor]:
    """The offline policy (:mod:`nbdi.rl.offline`) a flat method starts from and is penalised
    toward (None for methods without one); a clear error where it does not fit the environment."""
    if not spec.offline:
        return None
    if not cfg.offline:
        raise ValueError(f"method {cfg.method} needs --offline RUN (a run of `nbdi offline fit --algo "
                         f"{spec.offline}`)")
    from .offline import load_offline_policy

    actor, meta = load_offline_policy(cfg.offline)
    where = f"{cfg.offline} on {cfg.env}"
    if meta["algo"] != spec.offline:
        raise ValueError(f"{cfg.offline}: a {meta['algo']} policy; method {cfg.method} needs --algo {spec.offline}")
    if meta["state_dim"] != state0.shape[-1] or meta["action_dim"] != action_dim:
        raise ValueError(f"{where}: the policy reads states of size {meta['state_dim']} and acts in "
                         f"{meta['action_dim']} dims; the environment has {state0.shape[-1]} and {action_dim}")
    want = tuple(view0.shape) if view0 is not None else None
    have = tuple(meta["image_shape"]) if meta["image_shape"] else None
    if want != have:
        raise ValueError(f"{where}: the policy reads views of shape {have}, the environment gives {want} (fit it "
                         f"with --set obs=... and frame_stack to match)")
    return actor


class Learner:
    """Everything of one run that a checkpoint holds; built from an :class:`RLConfig`."""

    def __init__(self, cfg: RLConfig):

        spec = get_method(cfg.method)
        require_choice(cfg.eval_policy, "eval_policy", ("mean", "sample", "both"))
        check_backend(cfg.executor)  # before the environments are built
        self.cfg = cfg
        make = make_env_fn(cfg)
        self.envs = EnvBatch(make, cfg.envs, derive_seed(cfg.seed, "train-env"), workers=cfg.env_workers)
        self.eval_envs = EnvBatch(make, cfg.eval_episodes, derive_seed(cfg.seed, "eval-env"),
                                  workers=cfg.env_workers)
        probe, probe_info = self.envs.first_reset()
        # an environment that scores its episodes (info["score"], e.g. blocks stacked) gets score columns
        self.scored = "score" in probe_info
        # the largest return the task allows (the env's reset info; NaN where it gives none): no Q may exceed it
        self.return_bound = float(probe_info.get("return_bound", math.nan))
        state0, view0 = split_obs(probe, cfg.env)
        action_dim = self.envs.action_low.shape[0]
        if cfg.sac.critic_obs == "auto":  # the env's default (nbdi.envs.sac_reads_views)
            cfg = dataclasses.replace(cfg, sac=dataclasses.replace(
                cfg.sac, critic_obs="views" if sac_reads_views(cfg.env) else "state"))
            self.cfg = cfg
        self.skills = None
        if not spec.uses_skills:
            image_shape = view0.shape if view0 is not None else None
            prior_policy = offline_policy(cfg, spec, state0, view0, action_dim)
            self.sac = SAC(cfg.sac, state0.shape[-1], action_dim, image_shape, prior_policy=prior_policy,
                           family=env_family(cfg.env))
            self.horizon, self.executor, self.preprocess = 1, flat_executor, (lambda s: np.asarray(s, np.float32))
            choice_dim, prior_dim = action_dim, (action_dim if prior_policy is not None else 0)
        else:
            from ..skills.train import LoadedSkills

            if not cfg.skills:
                raise ValueError(f"method {cfg.method} needs --skills RUN (a run of `nbdi skills fit "
                                 f"--mode {cfg.method}`)")
            self.skills = LoadedSkills.load(cfg.skills)
            check_skills_fit_method(self.skills, cfg.skills, spec)
            check_skills_fit_env(self.skills, f"{cfg.skills} on {cfg.env}", state0, view0, action_dim)
            image_shape = tuple(self.skills.meta["image_shape"]) if self.skills.uses_images else None
            self.sac = SAC(cfg.sac, state0.shape[-1], self.skills.latent_dim, image_shape,
                           skill_model=self.skills.model, family=env_family(cfg.env))
            self.horizon = self.skills.horizon
            self.executor = method_skill_executor(self.skills.model, spec, cfg.executor)
            self.preprocess = self.skills.normaliser
            choice_dim, prior_dim = self.skills.latent_dim, self.skills.latent_dim
        if not self.sac.reads_views:
            image_shape = None  # views neither stored nor passed to the networks (the executor still reads them)
        self.uses_images = image_shape is not None
        self.update_name = resolve_update(self.sac)  # the implementation sac.update names
        self.update = make_update(self.sac)
        self.policy = RolloutPolicy(self.sac, image_shape, cfg.executor)
        self.rng = np.random.default_rng(derive_seed(cfg.seed, "learner"))
        self.novelty = transition_novelty(cfg, spec, state0, view0)
        # evaluation: the run-time termination, never the intrinsic reward (evaluations report the task's)
        self.eval_novelty = dataclasses.replace(self.novelty, intrinsic_scale=0.0) if self.novelty else None
        self.episodes_before = 0  # finished training episodes of the runs this one resumed
        self.collector = SMDPCollector(self.envs, self.executor, horizon=self.horizon, gamma=self.sac.gamma,
                                       choice_dim=choice_dim, preprocess=self.preprocess,
                                       sample_termination=cfg.sample_termination, rng=self.rng,
                                       min_skill_length=min(cfg.min_skill_length, self.horizon),
                                       novelty=self.novelty)
        # capacity: a choice per env step at most; no more than the run can fill
        self.replay = ReplayBuffer(min(cfg.buffer_size, cfg.steps + cfg.envs), state0.shape[-1], choice_dim,
                                   image_shape, prior_dim)
        self.env_steps = 0
        self.choices = 0  # transitions stored
        self.update_credit = 0.0
        self.episode_offset = 0
        self.last_eval: Optional[dict[str, float]] = None  # the latest evaluation, which rows carry on

    # ------------------------------------------------------------------ acting
    def choose(self, idx: np.ndarray, state: np.ndarray, view: Optional[np.ndarray], *, deterministic: bool = False,
               random_actions: bool = False) -> np.ndarray:
        if random_actions:
            return self.rng.uniform(-1, 1, (len(idx), self.collector.choice.shape[1])).astype(np.float32)
        return self.policy.choose(state[idx], view[idx] if view is not None else None, deterministic=deterministic)

    def _prior_outputs(self, state, view):
        return self.policy.prior_outputs(state, view)

    def store(self, tr: dict) -> int:
        n = len(tr["reward"])
        if n == 0:
            return 0
        if self.sac.prior is not None:
            tr["prior_mu"], tr["prior_logstd"] = self._prior_outputs(tr["state"], tr.get("image"))
            tr["next_prior_mu"], tr["next_prior_logstd"] = self._prior_outputs(tr["next_state"], tr.get("next_image"))
        self.replay.add(tr)
        self.choices += n
        return n

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict[str, float]:
        """One episode per evaluation environment (fresh seeds each time), with the policy's mean
        choices (``eval_policy: mean``), sampled ones (``sample``) or both on the same episodes
        (``both``, the default: the sampled figures under ``eval_sample_*``)."""
        if self.cfg.eval_policy != "both":
            return self._evaluate(deterministic=self.cfg.eval_policy == "mean")
        # the sampled episodes draw from a stream of their own, so that training goes exactly as
        # with eval_policy: mean (whose evaluation draws nothing)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(derive_seed(self.cfg.seed, "sampled-eval", self.env_steps))
            sampled = self._evaluate(deterministic=False)
        return {**self._evaluate(deterministic=True),
                **{k.replace("eval_", "eval_sample_"): v for k, v in sampled.items()}}

    def _evaluate(self, deterministic: bool) -> dict[str, float]:
        # the sampled policy samples the termination too where training does (sample_termination);
        # the mean policy ends a skill at p > 0.5. Its draws come from a generator of their own.
        sample_end = self.cfg.sample_termination and not deterministic
        col = SMDPCollector(self.eval_envs, self.executor, horizon=self.horizon, gamma=self.sac.gamma,
                            choice_dim=self.collector.choice.shape[1], preprocess=self.preprocess,
                            min_skill_length=self.collector.min_skill_length, novelty=self.eval_novelty,
                            sample_termination=sample_end,
                            rng=np.random.default_rng(derive_seed(self.cfg.seed, "eval-termination", self.env_steps)))
        col.reset(episode_offset=self.env_steps)  # a new set of episodes for every evaluation
        n = self.eval_envs.n
        done = np.zeros(n, bool)
        returns, successes, scores = np.zeros(n), np.full(n, np.nan), np.full(n, np.nan)
        while not done.all():
            idx = np.flatnonzero(col.need_choice)
            if len(idx):
                col.set_choices(idx, self.choose(idx, col.state, col.view, deterministic=deterministic))
            before = len(col.stats.returns)
            col.step()
            for j in range(before, len(col.stats.returns)):
                i = col.stats.envs[j]
                if not done[i]:
                    done[i] = True
                    returns[i], successes[i] = col.stats.returns[j], col.stats.successes[j]
                    scores[i] = col.stats.scores[j]
        out = {"eval_return": float(returns.mean()), "eval_success": float(np.nanmean(successes))
               if np.isfinite(successes).any() else math.nan}
        if self.scored:
            out["eval_score"] = float(np.nanmean(scores)) if np.isfinite(scores).any() else math.nan
        return out

    @property
    def episodes(self) -> int:
        """Training episodes finished so far, across resumes."""
        return self.episodes_before + len(self.collector.stats.returns)

    # ------------------------------------------------------------------ checkpoints
    def save(self, ckpt_dir: Path, *, with_replay: bool = True) -> None:
        replay_name = f"replay_{self.env_steps}.npz" if with_replay else None
        if with_replay:
            self.replay.save(ckpt_dir / replay_name)
        obj = {"sac": self.sac.state_dict(), "env_steps": self.env_steps, "choices": self.choices,
               "episodes": self.episodes,
               "update_credit": self.update_credit, "episode_offset": self.envs._episode,
               "last_eval": self.last_eval,
               "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "replay": replay_name}
        with atomic_path(ckpt_dir / "last.pt", suffix=".pt") as tmp:
            torch.save(obj, tmp)
        for old in ckpt_dir.glob("replay_*.npz"):  # the checkpoint now points at the new one
            if old.name != replay_name:
                old.unlink(missing_ok=True)

    def read_checkpoint(self, ckpt_dir: Path) -> dict:
        """``ckpt_dir/last.pt``, checked against this learner before anything is written: a critic
        that read the views resumes only with a config whose critic reads them (and the reverse)."""
        ck = load_checkpoint(ckpt_dir / "last.pt")
        saved_views = any(k.startswith("obs.conv") for k in ck["sac"]["critic"])
        if saved_views != (self.sac.critic.obs.conv is not None):
            from ..runs import RunFolderError

            was, now = ("views", "state") if saved_views else ("state", "views")
            raise RunFolderError(f"{ckpt_dir.parent}: the checkpoint's critic reads the {was}, this config's the "
                                 f"{now}; resume with --set sac.critic_obs={was} (runs before sac.critic_obs "
                                 f"existed read the views)")
        return ck

    def load(self, ckpt_dir: Path, ck: Optional[dict] = None) -> None:
        """Continue from ``ckpt_dir`` (its checkpoint ``ck`` when already read)."""
        ck = ck if ck is not None else self.read_checkpoint(ckpt_dir)
        self.sac.load_state_dict(ck["sac"])
        self.env_steps, self.choices = int(ck["env_steps"]), int(ck["choices"])
        if ck["replay"] is not None:
            self.replay.load(ckpt_dir / ck["replay"])
        elif self.env_steps < self.cfg.steps:
            from ..runs import RunFolderError

            raise RunFolderError(f"{ckpt_dir.parent}: the run finished at {self.env_steps} env steps without "
                                 f"keeping its replay buffer, so it cannot train to {self.cfg.steps}; start "
                                 f"again with --overwrite (and --set keep_replay=true to keep it next time)")
        # training episodes finished before the checkpoint (the collector counts from 0 again)
        self.episodes_before = int(ck["episodes"])
        self.update_credit = float(ck["update_credit"])
        self.episode_offset = int(ck["episode_offset"])
        self.last_eval = ck.get("last_eval")  # absent from older checkpoints: the last row's then
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])


def _length_histogram(lengths: list[int], horizon: int) -> dict[str, float]:
    arr = np.asarray(lengths)
    out = {}
    for lo, hi in SKILL_LENGTH_TABLE:
        out[f"skill_len_{lo}_{hi}"] = float(((arr >= lo) & (arr <= hi)).mean()) if len(arr) else math.nan
    out["skill_len_mean"] = float(arr.mean()) if len(arr) else math.nan
    out["skill_frac_short"] = float((arr < horizon).mean()) if len(arr) else math.nan
    return out


def _crossed(steps: int, stride: int, interval: int) -> bool:
    """Did the last lock-step (``stride`` env steps) reach a multiple of ``interval``?"""
    return interval > 0 and steps // interval > (steps - stride) // interval


def _truncate_metrics(run, env_steps: int) -> None:
    """Drop metric rows logged after the checkpoint we resume from (they will be redone)."""
    import csv

    path = run.metrics_path
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    col = header.index("env_steps")
    # a row a kill cut short (fewer fields than the header) is dropped with the rows after the checkpoint
    keep = [r for r in body if len(r) == len(header) and r[col] and int(float(r[col])) <= env_steps]
    with atomic_path(path, suffix=".csv") as tmp:
        with open(tmp, "w", newline="") as f:
            csv.writer(f).writerows([header, *keep])


def budget_problems(cfg: RLConfig) -> list[str]:
    """What a run of ``cfg`` cannot do within its budget, said before it starts (it still runs)."""
    problems = []
    if cfg.steps <= cfg.learning_starts:
        problems.append(f"--steps {cfg.steps} ends before learning_starts ({cfg.learning_starts} env steps): the "
                        f"agent makes no gradient update and its evaluation is of the untrained policy; "
                        f"raise --steps or lower it with --set learning_starts=N")
    return problems


def config_as_run(cfg: RLConfig, learner: Learner) -> RLConfig:
    """The config as it ran: the implementation and precision "auto" resolved to on this machine
    (bf16 only where the CPU computes it natively; the reference update is float32), the critic's
    observations, gamma and delta as the Learner resolved them."""
    precision = "fp32" if learner.update_name == "reference" else resolve_precision(cfg.sac.precision)
    return dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, gamma=learner.sac.gamma,
                                                            target_divergence=learner.sac.delta,
                                                            update=learner.update_name, precision=precision,
                                                            critic_obs=learner.cfg.sac.critic_obs))


def carried_evaluation(cfg: RLConfig, learner: Learner, previous: list[dict]) -> dict[str, float]:
    """The evaluation every metrics row carries until the next one: none yet (NaN), or for a resumed
    run the one in its checkpoint (an evaluation between the last row and the checkpoint is in no
    row yet), else its last row's, as the uninterrupted run's rows would."""
    keys = ("eval_return", "eval_success", "eval_score") if learner.scored else ("eval_return", "eval_success")
    last = {k: math.nan for k in keys}
    if cfg.eval_policy == "both":
        last.update({k.replace("eval_", "eval_sample_"): math.nan for k in keys})
    if learner.last_eval is not None:
        last.update(learner.last_eval)
    elif previous:
        last.update({k: float(previous[-1][k]) for k in last if previous[-1].get(k) not in (None, "")})
    return last


def metrics_row(learner: Learner, ep_seen: int, last_eval: dict, losses: dict[str, list[float]], since: tuple) -> dict:
    """A metrics row: the episodes finished since the last row (return, success, score), the
    carried evaluation, the executed skills' lengths, the updates' mean losses and the rates
    since ``since = (t0, env steps, updates)``."""
    col, (t0, steps0, upd0) = learner.collector, since
    st, s = col.stats, learner.env_steps
    rets, succ = st.returns[ep_seen:], st.successes[ep_seen:]
    dt = time.perf_counter() - t0
    return {"env_steps": s, "episodes": learner.episodes, "updates": learner.sac.updates,
            "return": float(np.mean(rets)) if rets else math.nan,
            "success": float(np.nanmean(succ)) if rets and np.isfinite(succ).any() else math.nan,
            **({"score": float(np.nanmean(st.scores[ep_seen:])) if rets else math.nan} if learner.scored else {}),
            **last_eval, "choices": len(col.skill_lengths),
            **_length_histogram(col.skill_lengths, learner.horizon),
            **{k: float(np.mean(losses[k])) if losses.get(k) else math.nan
               for k in ("critic_loss", "actor_loss", "divergence", "omega", "q")},
            # the largest Q of the row's batches, beside the task's bound on any return
            "q_max": float(np.max(losses["q_max"])) if losses.get("q_max") else math.nan,
            "return_bound": learner.return_bound,
            "env_steps_per_s": (s - steps0) / dt, "updates_per_s": (learner.sac.updates - upd0) / dt}


def finish_run(cfg: RLConfig, saved: RLConfig, learner: Learner, run: Any) -> dict:
    """The final policy (``checkpoints/policy.pt``), the curves' plots and the run's summary."""
    with atomic_path(run.path / "checkpoints" / "policy.pt", suffix=".pt") as tmp:
        torch.save({"actor": learner.sac.actor.state_dict(), "config": dataclasses.asdict(saved)}, tmp)
    rows = read_metrics(run.path)
    x = [float(r["env_steps"]) for r in rows]
    series = lambda k: [float(r[k]) if r[k] not in ("", "nan") else math.nan for r in rows]  # noqa: E731
    title = f"{cfg.method} on {cfg.env}"
    plot_curves(run.path / "plots" / "return.png", x, {"train": series("return"), "eval": series("eval_return")},
                xlabel="env steps", ylabel="episode return", title=title)
    plot_curves(run.path / "plots" / "success.png", x, {"train": series("success"), "eval": series("eval_success")},
                xlabel="env steps", ylabel="success rate", title=title)
    if learner.scored:
        plot_curves(run.path / "plots" / "score.png", x, {"train": series("score"), "eval": series("eval_score")},
                    xlabel="env steps", ylabel="episode score", title=title)
    final = rows[-1]
    q_max = max((metric_float(r.get("q_max")) for r in rows if np.isfinite(metric_float(r.get("q_max")))),
                default=math.nan)
    if q_max > learner.return_bound:  # (False where the env gives no bound)
        print(f"nbdi rl: warning: the critic's largest Q, {q_max:.3g}, exceeds the largest return {cfg.env} allows, "
              f"{learner.return_bound:g} (metrics.csv: q_max)", file=sys.stderr)
    return {"method": cfg.method, "env": cfg.env, "seed": cfg.seed, "env_steps": learner.env_steps,
            "episodes": int(final["episodes"]), "updates": learner.sac.updates,
            "final_eval_return": float(final["eval_return"]), "final_eval_success": metric_float(final["eval_success"]),
            **({"final_eval_score": metric_float(final["eval_score"])} if learner.scored else {}),
            "q_max": q_max, "return_bound": learner.return_bound, "run_folder": str(run.path)}


def train_rl(cfg: RLConfig, run_dir: str | Path, *, resume: bool = False, overwrite: bool = False,
             progress: bool = True) -> dict:
    """Train the agent of ``cfg`` (SPEC stage 5: flat SAC, or skill-space SAC on the semi-MDP) into
    the run folder ``run_dir``: lock-steps of ``envs`` environments, choices where a skill ended,
    ``updates_per_choice`` updates per stored transition, evaluations, metrics rows and checkpoints
    at their intervals; ``resume`` continues a stopped run where the uninterrupted one would be."""
    reuse_large_allocations()  # the steps' large tensors reuse their pages (nbdi/memory.py)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed, deterministic_torch=False)
    learner = Learner(cfg)  # first, so that a bad environment is the error a user sees first
    if cfg.steps % cfg.envs:
        up = -(-cfg.steps // cfg.envs) * cfg.envs
        raise ValueError(f"--steps {cfg.steps} is not a multiple of --envs {cfg.envs}: the {cfg.envs} environments "
                         f"step in lock-step, so a run is a whole number of lock-steps; use --steps {up} (or change "
                         f"--envs)")
    for problem in budget_problems(cfg):
        print(f"nbdi rl: warning: {problem}", file=sys.stderr)
    saved = config_as_run(cfg, learner)
    ckpt_dir = Path(run_dir) / "checkpoints"
    # read (and checked) before Run records this config: a refused resume leaves the folder as it was
    ck = learner.read_checkpoint(ckpt_dir) if resume and (ckpt_dir / "last.pt").exists() else None
    run = Run(run_dir, saved, resume=resume, overwrite=overwrite)
    if ck is not None:
        learner.load(ckpt_dir, ck)
        _truncate_metrics(run, learner.env_steps)
        run.log(f"resumed at {learner.env_steps} env steps")
    elif resume:
        _truncate_metrics(run, -1)
    tb = ScalarWriter(run.path / "tb")
    col = learner.collector
    col.reset(episode_offset=learner.episode_offset)
    flat = not get_method(cfg.method).uses_skills
    E = cfg.envs
    losses: dict[str, list[float]] = {}
    since = (time.perf_counter(), learner.env_steps, learner.sac.updates)
    previous = read_metrics(run.path) if learner.env_steps else []
    # a resumed run logs where the uninterrupted one would: counted from its last kept row, not from
    # the checkpoint (a checkpoint between two rows would shift every later row off the seeds' grid)
    last_log, ep_seen = (int(float(previous[-1]["env_steps"])) if previous else 0), 0
    last_eval = carried_evaluation(cfg, learner, previous)
    bar = progress_bar(total=cfg.steps, desc=f"rl {cfg.method}", unit="step", disable=not progress,
                       initial=learner.env_steps)
    while learner.env_steps < cfg.steps:
        # act: a choice for every environment whose skill ended, then one lock-step
        idx = np.flatnonzero(col.need_choice)
        if len(idx):
            warmup = flat and learner.env_steps < cfg.learning_starts
            col.set_choices(idx, learner.choose(idx, col.state, col.view, random_actions=warmup))
        new = learner.store(col.step())
        learner.env_steps += E
        bar.update(E)
        # learn: updates_per_choice updates per transition stored, once the replay can fill a batch
        if learner.env_steps >= cfg.learning_starts and len(learner.replay) >= cfg.sac.batch_size:
            learner.update_credit += cfg.updates_per_choice * new
            while learner.update_credit >= 1.0:
                learner.update_credit -= 1.0
                for k, v in learner.update(learner.replay.sample(cfg.sac.batch_size, learner.rng)).items():
                    losses.setdefault(k, []).append(v)
        # evaluate, log, checkpoint at their intervals
        s = learner.env_steps
        if _crossed(s, E, cfg.eval_interval) or s >= cfg.steps:
            last_eval = learner.last_eval = learner.evaluate()
            run.log(f"eval at {s}: {last_eval}")
        if s - last_log >= cfg.log_interval or s >= cfg.steps:
            row = metrics_row(learner, ep_seen, last_eval, losses, since)
            run.log_metrics(row)
            tb.add_scalars(s, row)
            ep_seen, last_log = len(col.stats.returns), s
            col.skill_lengths.clear()
            losses.clear()
        if _crossed(s, E, cfg.checkpoint_interval) or s >= cfg.steps:
            learner.save(ckpt_dir, with_replay=s < cfg.steps or cfg.keep_replay)
    bar.close()
    tb.close()
    summary = finish_run(cfg, saved, learner, run)
    run.log(f"done: {summary}")
    run.close()
    learner.envs.close()
    learner.eval_envs.close()
    return summary
