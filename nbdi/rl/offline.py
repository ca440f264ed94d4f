"""``nbdi offline fit``: a flat policy learnt from the demonstrations, for ``bc-sac`` and ``iql-sac``
(the paper's flat offline baselines): SAC then starts from it and is penalised by its KL to it.

* **BC**: maximum likelihood of the demonstrated actions under the tanh-squashed Gaussian of
  flat SAC's actor (the same network, so the downstream agent is a copy of it).
* **IQL** (Kostrikov et al. 2022): ``V`` by expectile regression on the target twin critic,
  ``L(u) = |tau - 1(u < 0)| u^2`` with ``u = min_j Qbar_j(s, a) - V(s)`` (tau 0.7); ``Q`` by
  ``r + gamma (1 - done) V(s')``; the policy by advantage-weighted regression,
  ``-exp(beta (Qbar - V)) log pi(a | s)`` with weights capped at 100 (beta, the inverse
  temperature, 0.5: the paper's values).

The task-agnostic data has no reward. IQL sees ``reward: terminal`` by default: 1 on each
demonstration's last transition (done there), 0 elsewhere: the demonstrations end where the
task they were collected for was done, the only task signal the data carries, so V measures how
near a state is to finishing *some* demonstrated task and the advantage favours actions that make
progress. ``reward: zero`` makes every advantage 0 and IQL's policy the BC policy (a check).

The policy kept (``checkpoints/best.pt``) is the one, among those of every ``eval_every`` steps,
that best explains the held-out demonstrations (``val_fraction`` of the episodes): lowest
negative log-likelihood of their actions, each weighted, for IQL, by ``exp(beta (Qbar - V))``
of the *final* critic and value (1 for BC). Trained to the end, the Gaussian overfits: on the
40x40 maze data BC's held-out NLL was best (-5.7) after 1,000 steps and 4.2 after 5,000, its
training NLL -9.1: so narrow a prior would make every KL the downstream agent pays enormous.

Observations are those flat SAC reads: raw states (no normaliser) and, where the data has views,
``frame_stack`` stacked views, as the environment gives them. Actions must lie in [-1, 1] (flat
SAC's box, scaled to the environment's).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from ..checkpoints import load_checkpoint
from ..config import require, require_choice, require_ranges
from ..data import DatasetError, float32_conversions, load_dataset
from ..data.preprocess import split_episodes
from ..io import atomic_path
from ..methods import OFFLINE_ALGOS
from ..nets import ObsEncoder, mlp
from ..novelty.data import TransitionData, no_transitions
from ..progress import progress_bar
from ..runs import Run, best_checkpoint
from ..seeding import seed_everything
from .networks import GaussianActor, TwinCritic
from .sac import squashed_log_prob

ALGOS = OFFLINE_ALGOS
REWARDS = ("terminal", "zero")
ACTION_EDGE = 1.0 - 1e-4  # demonstrated actions at +-1 are moved inside, where atanh is finite


@dataclass
class OfflineFitConfig:
    data: str = ""
    algo: str = "bc"  # bc | iql
    steps: int = 20_000
    batch_size: int = 256
    lr: float = 3e-4
    hidden: int = 256  # flat SAC's actor (sac.actor_hidden, sac.actor_layers)
    layers: int = 2
    obs: str = "auto"  # state | both (state + views) | auto (both where the data has views)
    frame_stack: int = 2  # the environments' (nbdi/Maze*-v0: 2)
    expectile: float = 0.7  # IQL's tau
    inverse_temperature: float = 0.5  # IQL's beta (AWR)
    max_weight: float = 100.0
    gamma: float = 0.99
    tau: float = 0.005  # IQL's target critic
    reward: str = "terminal"  # terminal | zero (the module's docstring)
    val_fraction: float = 0.1
    eval_every: int = 500  # a candidate policy (and a validation row) every this many steps
    seed: int = 0
    threads: int = 0

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("steps", "batch_size", "hidden", "layers", "frame_stack", "eval_every"),
                       at_least_zero=("threads",), positive_finite=("lr", "inverse_temperature", "max_weight"),
                       fraction=("val_fraction",))
        require_choice(self.algo, "algo", ALGOS)
        require_choice(self.reward, "reward", REWARDS)
        require(0.0 < self.expectile < 1.0, "expectile", "a number in (0, 1)", self.expectile)
        require_choice(self.obs, "obs", ("state", "both", "auto"))


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """IQL's asymmetric square, ``|tau - 1(diff < 0)| diff^2``, elementwise."""
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return weight * diff.pow(2)


def awr_weight(q_target: torch.Tensor, v: torch.Tensor, cfg: "OfflineFitConfig") -> torch.Tensor:
    """IQL's advantage weights ``exp(beta (Qbar - V))``, capped at ``max_weight``."""
    return torch.exp(cfg.inverse_temperature * (q_target - v)).clamp(max=cfg.max_weight)


def bc_log_prob(actor: GaussianActor, state: torch.Tensor, image: Optional[torch.Tensor],
                action: torch.Tensor) -> torch.Tensor:
    """``log pi(a | s)`` of demonstrated actions under the tanh-squashed Gaussian."""
    mu, logstd = actor(state, image)
    pre_tanh = torch.atanh(action.clamp(-ACTION_EDGE, ACTION_EDGE))
    return squashed_log_prob(mu, logstd, pre_tanh)


class ValueNet(torch.nn.Module):
    def __init__(self, state_dim: int, image_shape: Optional[tuple[int, int, int]], hidden: int, layers: int):
        super().__init__()
        self.obs = ObsEncoder(state_dim, image_shape, [8, 16, 32], 64)
        self.net = mlp(self.obs.out_dim, hidden, layers, 1)

    def forward(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.net(self.obs(state, image)).squeeze(-1)


def _transitions(cfg: OfflineFitConfig):
    """The dataset's transitions as flat SAC sees them, the split of episodes, rewards and dones."""
    ds = load_dataset(cfg.data)
    use_images = cfg.obs == "both" or (cfg.obs == "auto" and "images" in ds)
    data = TransitionData(ds, use_images=use_images, frame_stack=cfg.frame_stack, normaliser=None)
    if np.issubdtype(data.actions.dtype, np.integer):
        raise DatasetError("discrete actions: bc-sac / iql-sac run flat SAC on a Box action space",
                           path=ds.source, key="actions")
    worst = float(np.abs(data.actions).max()) if len(data.actions) else 0.0
    if worst > 1.0 + 1e-6:
        raise DatasetError(f"actions must lie in [-1, 1] (flat SAC's box), found |a| up to {worst:.3g}",
                           path=ds.source, key="actions")
    rows = data.valid_rows()
    if not len(rows):
        raise no_transitions(ds, np.arange(ds.num_episodes), "demonstrations")
    # the last transition of each episode that has one: where its demonstration ended
    last = np.zeros(data.n, bool)
    ep = data.episode[rows]
    last[rows[np.r_[ep[1:] != ep[:-1], True]]] = True
    reward = (last & (cfg.reward == "terminal")).astype(np.float32)
    train_eps, val_eps = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)
    return ds, data, reward, last.astype(np.float32), data.valid_rows(train_eps), data.valid_rows(val_eps)


def fit_offline(cfg: OfflineFitConfig, run_dir: str | Path, *, overwrite: bool = False,
                progress: bool = True) -> dict:
    """Train the offline policy for ``steps``; ``run/checkpoints/best.pt`` holds the candidate
    that best explains the held-out demonstrations (the module's docstring), with its
    observation shapes for ``nbdi rl --offline``."""

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    ds, data, reward, done, train_rows, val_rows = _transitions(cfg)
    if not len(train_rows):
        raise ValueError(f"{cfg.data}: no training transitions")
    state_dim, action_dim = data.states.shape[1], data.actions.shape[1]
    image_shape = tuple(data.batch(train_rows[:1])["image"].shape[1:]) if data.use_images else None
    run = Run(run_dir, cfg, overwrite=overwrite)
    for note in float32_conversions(ds):
        run.log(note)
    actor = GaussianActor(state_dim, action_dim, image_shape, cfg.hidden, cfg.layers)
    params = list(actor.parameters())
    if cfg.algo == "iql":
        critic = TwinCritic(state_dim, action_dim, image_shape, cfg.hidden, cfg.layers)
        critic_target = copy.deepcopy(critic).requires_grad_(False)
        value = ValueNet(state_dim, image_shape, cfg.hidden, cfg.layers)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.lr)
        value_opt = torch.optim.Adam(value.parameters(), lr=cfg.lr)
    actor_opt = torch.optim.Adam(params, lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    rew_t, done_t = torch.from_numpy(reward), torch.from_numpy(done)

    def batch(rows: np.ndarray) -> dict:
        b = data.batch(rows)
        b["reward"], b["done"] = rew_t[rows], done_t[rows]
        return b

    held_out = batch(val_rows[:4096] if len(val_rows) else train_rows[:4096])

    def held_out_nll(policy: GaussianActor) -> torch.Tensor:
        with torch.no_grad():
            return -bc_log_prob(policy, held_out["state"], held_out.get("image"), held_out["action"])

    summary: dict = {}
    candidates: list[tuple[int, dict]] = []  # (step, actor state) every eval_every steps
    for step in progress_bar(range(1, cfg.steps + 1), desc=f"offline {cfg.algo}", unit="step", disable=not progress):
        b = batch(rng.choice(train_rows, cfg.batch_size))
        s, img, a = b["state"], b.get("image"), b["action"]
        logp = bc_log_prob(actor, s, img, a)
        row: dict = {}
        if cfg.algo == "bc":
            actor_loss = -logp.mean()
        else:
            with torch.no_grad():
                q_target = critic_target(s, img, a).min(0).values
                v_next = value(b["next_state"], b.get("next_image"))
            v = value(s, img)
            value_loss = expectile_loss(q_target - v, cfg.expectile).mean()
            value_opt.zero_grad(set_to_none=True)
            value_loss.backward()
            value_opt.step()
            y = b["reward"] + cfg.gamma * (1.0 - b["done"]) * v_next
            q = critic(s, img, a)
            critic_loss = 0.5 * ((q - y) ** 2).mean(-1).sum()
            critic_opt.zero_grad(set_to_none=True)
            critic_loss.backward()
            critic_opt.step()
            with torch.no_grad():
                for tp, sp in zip(critic_target.parameters(), critic.parameters()):
                    tp.lerp_(sp, cfg.tau)
                weight = awr_weight(q_target, v.detach(), cfg)
            actor_loss = -(weight * logp).mean()
            row = {"value_loss": float(value_loss.detach()), "critic_loss": float(critic_loss.detach()),
                   "v": float(v.detach().mean()),
                   "weight_mean": float(weight.mean())}
        actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        actor_opt.step()
        if step % cfg.eval_every == 0 or step == cfg.steps:
            summary = {"step": step, "actor_loss": float(actor_loss.detach()),
                       "val_nll": float(held_out_nll(actor).mean()), **row}
            run.log_metrics(summary)
            candidates.append((step, copy.deepcopy(actor.state_dict())))
    # the candidate that best explains the held-out demonstrations, weighted as IQL's final critic
    # weighs them (BC: all 1)
    with torch.no_grad():
        if cfg.algo == "iql":
            s, img = held_out["state"], held_out.get("image")
            val_weight = awr_weight(critic_target(s, img, held_out["action"]).min(0).values, value(s, img), cfg)
        else:
            val_weight = torch.ones(len(held_out["action"]))
    scratch = copy.deepcopy(actor)
    scores = []
    for _, state in candidates:
        scratch.load_state_dict(state)
        scores.append(float((val_weight * held_out_nll(scratch)).sum() / val_weight.sum()))
    best = int(np.argmin(scores))
    actor.load_state_dict(candidates[best][1])
    meta = {"algo": cfg.algo, "state_dim": state_dim, "action_dim": action_dim,
            "image_shape": list(image_shape) if image_shape else None, "hidden": cfg.hidden, "layers": cfg.layers,
            "frame_stack": cfg.frame_stack, "data": cfg.data}

    ckpt = run.path / "checkpoints" / "best.pt"
    ckpt.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(ckpt, suffix=".pt") as tmp:
        torch.save({"actor": actor.state_dict(), "meta": meta, "config": dataclasses.asdict(cfg)}, tmp)
    out = {"algo": cfg.algo, "steps": cfg.steps, "final_val_nll": summary.get("val_nll", math.nan),
           "kept_step": candidates[best][0], "kept_val_score": scores[best],
           "val_scores": {str(st): round(sc, 4) for (st, _), sc in zip(candidates, scores)},
           "train_transitions": int(len(train_rows)), "run_folder": str(run.path)}
    run.log(f"done: {out}")
    run.close()
    return out


def load_offline_policy(run: str | Path) -> tuple[GaussianActor, dict]:
    """The policy of an ``nbdi offline fit`` run and its meta (algo, observation shapes)."""

    ck = load_checkpoint(best_checkpoint(run, "offline policy", "nbdi offline fit"))
    meta = ck["meta"]
    image_shape = tuple(meta["image_shape"]) if meta["image_shape"] else None
    actor = GaussianActor(meta["state_dim"], meta["action_dim"], image_shape, meta["hidden"], meta["layers"])
    actor.load_state_dict(ck["actor"])
    return actor, meta
