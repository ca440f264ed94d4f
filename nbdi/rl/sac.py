"""SAC for flat actions and for skills on the semi-MDP (SPEC stages 5-6): the reference update.

A transition is ``(s, u, R, s', k, done)``: ``u`` is an action (flat, ``k = 1``) or a skill ``z``
(chosen at ``s``, run for ``k`` steps, ``R = sum_{i<k} gamma^i r_i``). The critic target is

    y = R + gamma^k (1 - done) (min_j Qbar_j(s', u') - omega D(s')),    u' ~ pi(. | s')

and the actor minimises ``omega D(s) - min_j Q_j(s, u)``, ``u ~ pi(. | s)``, where the divergence
``D`` is

* flat SAC: ``log pi(u | s)`` of the tanh-squashed Gaussian (a one-sample entropy estimate);
* skill SAC: ``KL(pi(. | s) || p(. | s))`` against the frozen skill prior, analytic for the two
  diagonal Gaussians (no squashing in the latent space);
* flat SAC with a prior policy (``bc-sac``, ``iql-sac``): ``KL(pi(. | s) || p(. | s))`` against the
  frozen offline policy, analytic on the Gaussians before the tanh (tanh is a bijection, so this is
  the KL of the squashed action distributions), the prior's std floored at ``prior_min_std`` and
  the KL clipped at ``prior_max_divergence``.

``omega`` is tuned so that ``D`` tracks a target ``delta`` (``-target_entropy`` for flat SAC):
``loss(log omega) = -log omega * (D - delta)``. ``done`` is a true terminal only: a time-limit
truncation is bootstrapped.

This module is the algorithm as a reader should see it: :meth:`SAC.update` computes the losses
with autograd and steps the optimisers. The learner runs whichever implementation
:func:`nbdi.rl.sac_updates.make_update` picks; the faster ones (:mod:`nbdi.rl.sac_analytic`)
compute this same update and are tested against it.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import torch
from torch.nn import functional as F

from ..config import positive, require, require_ranges
from ..defaults import FAMILIES, SKILL_GAMMA
from ..nets import gaussian_kl, gaussian_sample
from ..precision import PRECISIONS, flush_denormals
from .networks import GaussianActor, PolicyPrior, TwinCritic

if TYPE_CHECKING:
    from ..skills.model import SkillModel

UPDATES = ("auto", "reference", "analytic", "compiled")
CRITIC_OBS = ("auto", "state", "views")


@dataclass
class SACConfig:
    batch_size: int = 256
    lr: float = 3e-4
    tau: float = 5e-3
    gamma: Optional[float] = None  # per env step; unset: 0.99 flat, 0.99 ** (1/10) skills (SPEC)
    critic_hidden: int = 256
    critic_layers: int = 2
    actor_hidden: int = 256  # flat SAC (a skill policy copies the prior's architecture)
    actor_layers: int = 2
    # delta; unset: the action dimension (flat SAC) or the env family's (nbdi.defaults.FAMILIES)
    target_divergence: Optional[float] = None
    omega_init: float = 0.1
    tune_omega: bool = True
    # bc-sac / iql-sac: the offline prior's std floor in the KL (PolicyPrior; 0: none). At 0.1, a
    # mean 0.1 away from the prior's (before the tanh) costs 0.5 nats per dimension: the kitchen's
    # delta of 5 lets the policy move about that far in each of its 9 dimensions. Without it the KL
    # to a policy fit to scripted demonstrations reached 1e5-1e6 nats (docs/results/baselines/baselines.md)
    prior_min_std: float = 0.1
    # bc-sac / iql-sac: D is clipped at this many nats in the critic's targets, the actor's loss and
    # omega's (SPiRL's flat-prior agent clips its divergence at 100 too); null: no clip
    prior_max_divergence: Optional[float] = 100.0
    # image environments: what the critic (and flat SAC's own policy) read: views (the state and a
    # conv encoder of the stacked views, trained by the critic's loss) | state (the state vector
    # alone, as SPiRL's maze critics) | auto (the env family's, nbdi.defaults.FAMILIES: the state on
    # the maze, the views on stacking; `nbdi rl` on an environment not of this project: the views,
    # nbdi.envs.sac_reads_views). A skill policy, or one started from an offline policy, reads
    # what its prior reads
    critic_obs: str = "auto"
    # which implementation computes the update (nbdi.rl.sac_updates): reference (autograd, this
    # module) | analytic (hand-derived backward passes, vector observations) | compiled (the
    # analytic update as one torch.compile'd graph; needs a C++ compiler) | auto (the fastest
    # one measured to learn as the reference does: see docs/rl.md)
    update: str = "auto"
    # the analytic updates' wide (256 x 256) products: fp32, or bf16 (mixed precision: weights,
    # gradients, Q and the losses stay float32), or auto (bf16 where the CPU computes it natively;
    # the reference update always runs in float32)
    precision: str = "auto"
    # flush denormal floats to zero in this process (nbdi.precision.flush_denormals): Adam's
    # moments of dead ReLU units decay into denormals, which slow every update down
    flush_denormals: bool = True

    def __post_init__(self) -> None:
        require_ranges(self, at_least_one=("batch_size", "critic_hidden", "critic_layers", "actor_hidden",
                                           "actor_layers"))
        require(positive(self.lr), "lr", "a positive finite learning rate", self.lr)
        require(positive(self.tau) and self.tau <= 1, "tau", "a number in (0, 1]", self.tau)
        require(self.gamma is None or (positive(self.gamma) and self.gamma <= 1), "gamma",
                "a discount in (0, 1] (or null for the default)", self.gamma)
        require(positive(self.omega_init), "omega_init", "a positive finite number", self.omega_init)
        require(math.isfinite(self.prior_min_std) and self.prior_min_std >= 0, "prior_min_std",
                "a finite number >= 0 (0: no floor)", self.prior_min_std)
        require(self.prior_max_divergence is None or positive(self.prior_max_divergence), "prior_max_divergence",
                "a positive finite number of nats (or null: no clip)", self.prior_max_divergence)
        require(self.target_divergence is None or math.isfinite(self.target_divergence), "target_divergence",
                "a finite number (or null for the default)", self.target_divergence)
        require(self.update in UPDATES, "update", f"one of {', '.join(UPDATES)}", self.update)
        require(self.critic_obs in CRITIC_OBS, "critic_obs", f"one of {', '.join(CRITIC_OBS)}", self.critic_obs)
        require(self.precision in PRECISIONS, "precision", f"one of {', '.join(PRECISIONS)}", self.precision)

    @classmethod
    def from_old_keys(cls, data: dict) -> dict:
        """The config.yaml of runs before ``update`` existed: ``fused: false`` ran the reference,
        ``fused`` (the default) the analytic update, ``compile: true`` with it the compiled one."""
        fused, compiled = data.pop("fused", None), data.pop("compile", None)
        if (fused is not None or compiled is not None) and "update" not in data:
            data["update"] = "reference" if fused is False else ("compiled" if compiled else "analytic")
        return data


def critic_target(reward: torch.Tensor, k: torch.Tensor, done: torch.Tensor, gamma: float,
                  next_q_min: torch.Tensor, next_divergence: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    """The SMDP target ``R + gamma^k (1 - done) (min_j Qbar_j(s', u') - omega D(s'))``, elementwise."""
    return reward + torch.pow(gamma, k) * (1.0 - done) * (next_q_min - omega * next_divergence)


def squashed_log_prob(mu: torch.Tensor, logstd: torch.Tensor, pre_tanh: torch.Tensor) -> torch.Tensor:
    """``log pi(tanh(x))`` for ``x ~ N(mu, std)``, with the change of variables in a stable form."""
    std = logstd.exp()
    logp = (-0.5 * ((pre_tanh - mu) / std) ** 2 - logstd - 0.5 * math.log(2 * math.pi)).sum(-1)
    # log(1 - tanh(x)^2) = 2 (log 2 - x - softplus(-2x))
    return logp - (2 * (math.log(2) - pre_tanh - F.softplus(-2 * pre_tanh))).sum(-1)


def critic_reads_views(cfg: SACConfig, family: str) -> bool:
    """Whether the critic (and flat SAC's own policy) read the views, ``critic_obs`` resolved."""
    if cfg.critic_obs == "auto":
        if family not in FAMILIES:
            raise ValueError(f"unknown env family '{family}' (choose from {', '.join(FAMILIES)})")
        return FAMILIES[family].sac_views
    return cfg.critic_obs == "views"


def default_target_divergence(kl_to_prior: bool, action_dim: int, family: str) -> float:
    """delta when the config leaves it unset: the action dimension for flat SAC (SAC's usual
    target entropy ``-dim``), the env family's value for a KL to a prior (skill SAC, and flat SAC
    with a prior policy)."""
    if not kl_to_prior:
        return float(action_dim)
    if family not in FAMILIES:
        raise ValueError(f"unknown env family '{family}' (choose from {', '.join(FAMILIES)})")
    return FAMILIES[family].target_divergence


class SAC:
    """Networks, optimisers and the reference update. ``skill_model``: a trained skill model
    (skill SAC: the policy starts as a copy of its prior, the KL is to a frozen copy of it) or
    None (flat SAC, tanh-squashed actions in [-1, 1]). ``prior_policy``: flat SAC that starts as a
    copy of this offline policy and is penalised by the KL to a frozen copy of it. ``family``: the
    env family whose delta applies when the config leaves it unset (a KL to a prior)."""

    def __init__(self, cfg: SACConfig, state_dim: int, action_dim: int,
                 image_shape: Optional[tuple[int, int, int]] = None, *, skill_model: Optional[SkillModel] = None,
                 family: str = "maze", prior_policy: Optional[GaussianActor] = None):
        self.cfg = cfg
        if cfg.flush_denormals:
            flush_denormals()
        if skill_model is not None and prior_policy is not None:
            raise ValueError("SAC: a skill model or a prior policy, not both")
        self.skills = skill_model is not None
        self.kl_to_prior = self.skills or prior_policy is not None  # D is a KL (else the entropy term)
        self.action_dim = action_dim
        # the critic's and flat SAC's own policy's views (None: they read the state alone)
        own_views = image_shape if critic_reads_views(cfg, family) else None
        if self.skills:
            self.actor = GaussianActor.from_skill_prior(skill_model)
            self.prior = copy.deepcopy(skill_model).eval()
            for p in self.prior.parameters():
                p.requires_grad_(False)
        elif prior_policy is not None:
            self.actor = copy.deepcopy(prior_policy)
            self.prior = PolicyPrior(prior_policy, cfg.prior_min_std)
        else:
            self.actor = GaussianActor(state_dim, action_dim, own_views, cfg.actor_hidden, cfg.actor_layers)
            self.prior = None
        self.critic = TwinCritic(state_dim, action_dim, own_views, cfg.critic_hidden, cfg.critic_layers)
        self.critic_target = copy.deepcopy(self.critic)
        for p in self.critic_target.parameters():
            p.requires_grad_(False)
        self.gamma = cfg.gamma if cfg.gamma is not None else (SKILL_GAMMA if self.skills else 0.99)
        self.delta = cfg.target_divergence if cfg.target_divergence is not None else \
            default_target_divergence(self.kl_to_prior, action_dim, family)
        self.log_omega = torch.tensor(math.log(cfg.omega_init), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, fused=True)
        self.omega_opt = torch.optim.Adam([self.log_omega], lr=cfg.lr, fused=True)
        self.updates = 0

    @property
    def reads_views(self) -> bool:
        """Whether any of its networks (policy, critic, prior) reads the views: where none does,
        the views need neither be stored nor passed."""
        encoders = [self.actor.obs, self.critic.obs] + ([self.prior.prior_obs] if self.prior is not None else [])
        return any(enc.conv is not None for enc in encoders)

    # ------------------------------------------------------------------ policy
    def prior_dist(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> tuple[torch.Tensor,
                   torch.Tensor]:
        """The frozen prior's ``(mu, logstd)`` (skill SAC; flat SAC with a prior policy)."""
        return self.prior.prior_dist(state, image)

    def sample(self, state: torch.Tensor, image: Optional[torch.Tensor] = None, *,
               deterministic: bool = False) -> tuple[torch.Tensor, ...]:
        """A choice ``u`` from the policy (the mean when ``deterministic``) with what its
        divergence needs: ``(u, mu, logstd)`` for skills, ``(tanh(x), mu, logstd, x)`` flat."""
        mu, logstd = self.actor(state, image)
        x = mu if deterministic else gaussian_sample(mu, logstd, torch.randn_like(mu))
        if self.skills:
            return x, mu, logstd
        return torch.tanh(x), mu, logstd, x

    def divergence(self, mu: torch.Tensor, logstd: torch.Tensor, pre_tanh: Optional[torch.Tensor] = None,
                   prior_mu: Optional[torch.Tensor] = None, prior_logstd: Optional[torch.Tensor] = None
                   ) -> torch.Tensor:
        """``D``: the KL to the prior (skills, or a prior policy) or ``log pi(u)`` of the squashed
        Gaussian (flat)."""
        if self.kl_to_prior:
            kl = gaussian_kl(mu, logstd, prior_mu, prior_logstd)
            if not self.skills and self.cfg.prior_max_divergence is not None:
                kl = kl.clamp(max=self.cfg.prior_max_divergence)
            return kl
        return squashed_log_prob(mu, logstd, pre_tanh)

    def _sample_with_divergence(self, state, image, prior_mu, prior_logstd):
        if self.skills:
            u, mu, logstd = self.sample(state, image)
            return u, self.divergence(mu, logstd, prior_mu=prior_mu, prior_logstd=prior_logstd)
        u, mu, logstd, x = self.sample(state, image)
        return u, self.divergence(mu, logstd, pre_tanh=x, prior_mu=prior_mu, prior_logstd=prior_logstd)

    @property
    def omega(self) -> float:
        return float(self.log_omega.detach().exp())

    # ------------------------------------------------------------------ the reference update
    def update(self, b: dict) -> dict[str, float]:
        """One gradient step on a batch (tensors): ``state, image?, action, reward, k, done,
        next_state, next_image?`` and for skill SAC ``prior_mu, prior_logstd, next_prior_mu,
        next_prior_logstd`` (the frozen prior's outputs, cached in the replay buffer)."""
        omega = self.log_omega.exp().detach()

        # critic: regress both Q_j(s, u) onto the SMDP target from the target critic at s'
        with torch.no_grad():
            u_next, d_next = self._sample_with_divergence(b["next_state"], b.get("next_image"),
                                                          b.get("next_prior_mu"), b.get("next_prior_logstd"))
            q_next = self.critic_target(b["next_state"], b.get("next_image"), u_next).min(0).values
            y = critic_target(b["reward"], b["k"], b["done"], self.gamma, q_next, d_next, omega)
        features = self.critic.obs(b["state"], b.get("image"))
        q = self.critic.head(features, b["action"])
        critic_loss = 0.5 * ((q - y) ** 2).mean(-1).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        # actor: omega D(s) - min_j Q_j(s, u), the gradient reaching the actor through u only (the
        # critic's weights are frozen for this pass and its encoded observations reused)
        critic_params = list(self.critic.parameters())
        for p in critic_params:
            p.requires_grad_(False)
        u, d = self._sample_with_divergence(b["state"], b.get("image"), b.get("prior_mu"), b.get("prior_logstd"))
        q_pi = self.critic.head(features.detach(), u).min(0).values
        actor_loss = (omega * d - q_pi).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        for p in critic_params:
            p.requires_grad_(True)

        # omega: toward the target divergence delta
        d_mean = d.detach().mean()
        if self.cfg.tune_omega:
            omega_loss = -self.log_omega * (d_mean - self.delta)
            self.omega_opt.zero_grad(set_to_none=True)
            omega_loss.backward()
            self.omega_opt.step()

        # the target critic follows the critic (Polyak averaging)
        with torch.no_grad():
            for target, source in zip(self.critic_target.parameters(), critic_params):
                target.lerp_(source, self.cfg.tau)
        self.updates += 1
        return {"critic_loss": float(critic_loss.detach()), "actor_loss": float(actor_loss.detach()),
                "divergence": float(d_mean), "omega": float(omega), "q": float(q.detach().mean()),
                "q_max": float(q.detach().max())}

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(), "log_omega": self.log_omega.detach().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "omega_opt": self.omega_opt.state_dict(), "updates": self.updates}

    def load_state_dict(self, d: dict) -> None:
        self.actor.load_state_dict(d["actor"])
        self.critic.load_state_dict(d["critic"])
        self.critic_target.load_state_dict(d["critic_target"])
        with torch.no_grad():
            self.log_omega.copy_(d["log_omega"])
        self.actor_opt.load_state_dict(d["actor_opt"])
        self.critic_opt.load_state_dict(d["critic_opt"])
        self.omega_opt.load_state_dict(d["omega_opt"])
        self.updates = int(d["updates"])
