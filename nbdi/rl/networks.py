"""Actor and twin-critic networks for SAC, on vector states optionally joined by image views.

The twin critics are one *ensemble* MLP: each layer holds both critics' weights as a
``(2, in, out)`` tensor and runs them in one batched matrix product, so that the two Q
functions (and their targets) cost one pass instead of two. Where the critic reads the views
(``sac.critic_obs``), both critics share one image encoder, trained by the critic loss (as in
DrQ); the actor has its own.
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING, Optional, Sequence

import torch
from torch import nn

from ..nets import ObsEncoder, gaussian_head, mlp

if TYPE_CHECKING:
    from ..skills.model import SkillModel


class EnsembleLinear(nn.Module):
    def __init__(self, n: int, inp: int, out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(inp)  # nn.Linear's default initialisation, per member
        self.weight = nn.Parameter(torch.empty(n, inp, out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n, 1, out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (n, B, in) -> (n, B, out)
        return torch.baddbmm(self.bias, x, self.weight)


class TwinCritic(nn.Module):
    """``Q_j(s, u)`` for j = 1, 2; ``forward`` returns ``(2, B)``."""

    def __init__(self, state_dim: int, action_dim: int, image_shape: Optional[tuple[int, int, int]],
                 hidden: int = 256, layers: int = 2, conv_channels: Sequence[int] = (8, 16, 32),
                 image_features: int = 64,
                 n: int = 2):
        super().__init__()
        self.n = n
        self.obs = ObsEncoder(state_dim, image_shape, list(conv_channels), image_features)
        # the first layer of both critics is one (in, n * hidden) product: no copies of the input
        self.first = nn.Linear(self.obs.out_dim + action_dim, n * hidden)
        self.hidden_size = hidden
        self.hidden = nn.ModuleList(EnsembleLinear(n, hidden, hidden) for _ in range(layers - 1))
        self.out = EnsembleLinear(n, hidden, 1)

    def forward(self, state: torch.Tensor, image: Optional[torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        return self.head(self.obs(state, image), action)

    def head(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The Q values from already encoded observations."""
        x = torch.relu(self.first(torch.cat([features, action], dim=-1)))
        x = x.view(x.shape[0], self.n, self.hidden_size).transpose(0, 1)  # (n, B, hidden)
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return self.out(x).squeeze(-1)


class GaussianActor(nn.Module):
    """A diagonal Gaussian ``pi(u | s)``: the skill prior's architecture (so that a skill-space
    policy can start as a copy of the prior), or a smaller MLP for flat SAC."""

    def __init__(self, state_dim: int, out_dim: int, image_shape: Optional[tuple[int, int, int]],
                 hidden: int, layers: int, conv_channels: Sequence[int] = (8, 16, 32), image_features: int = 64):
        super().__init__()
        self.obs = ObsEncoder(state_dim, image_shape, list(conv_channels), image_features)
        self.net = mlp(self.obs.out_dim, hidden, layers, 2 * out_dim)

    def forward(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
        return gaussian_head(self.net(self.obs(state, image)))

    @classmethod
    def from_skill_prior(cls, skill_model: SkillModel) -> "GaussianActor":
        """A copy of the skill model's prior ``p(z | s)``: the policy starts where the prior is."""
        cfg = skill_model.cfg
        image_shape = None
        if skill_model.prior_obs.conv is not None:
            image_shape = skill_model.image_shape
        actor = cls(skill_model.state_dim, cfg.latent_dim, image_shape, cfg.prior_hidden, cfg.prior_layers,
                    cfg.conv_channels, cfg.image_features)
        actor.obs.load_state_dict(skill_model.prior_obs.state_dict())
        actor.net.load_state_dict(skill_model.prior.state_dict())
        return actor


class PolicyPrior(nn.Module):
    """A frozen copy of a flat policy (BC or IQL, :mod:`nbdi.rl.offline`) as the prior that SAC's
    KL penalty pulls toward; the attributes and ``prior_dist`` of a skill model's prior, so that
    the rollouts and the replay cache treat both alike.

    ``min_std`` > 0 floors the prior's std (before the tanh). A policy fit to near-deterministic
    demonstrations is nearly a point mass: on the kitchen's scripted data BC's std is below 0.02
    on 10 % of the action dimensions and at the head's clamp (4.5e-5) on 1 % of them a little off
    the data, where the KL of any other policy, ``(sigma^2 + (mu - mu_p)^2) / (2 sigma_p^2)`` per
    dimension, ran to 1e5-1e6 nats and swamped the reward in the critic's targets."""

    def __init__(self, actor: GaussianActor, min_std: float = 0.0):
        super().__init__()
        self.prior_obs = copy.deepcopy(actor.obs)
        self.prior = copy.deepcopy(actor.net)
        self.min_logstd = math.log(min_std) if min_std > 0 else None
        for p in self.parameters():
            p.requires_grad_(False)
        self.eval()

    def prior_dist(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> tuple[torch.Tensor,
                   torch.Tensor]:
        mu, logstd = gaussian_head(self.prior(self.prior_obs(state, image)))
        if self.min_logstd is not None:
            logstd = logstd.clamp(min=self.min_logstd)
        return mu, logstd
