"""The state-action novelty module: an Intrinsic Curiosity Module (Pathak et al., 2017).

- encoder ``phi(s)``: for vector observations one fully connected layer (hidden 120, the paper's
  kitchen size); for images three 4x4 convolutions with 8/16/32 channels (stride 2), plus a small
  embedding of the state vector when both are used;
- forward model ``f(phi(s), a) -> phi(s')``: one hidden layer (120 kitchen, 52 maze, 70 stacking);
- inverse model ``g(phi(s), phi(s')) -> a``: MSE for continuous actions, cross-entropy for
  discrete ones.

Loss ``(1 - beta) L_inv + beta L_fwd`` with ``beta = 0.2``. The forward loss sees *detached*
features (input and target), so the encoder is shaped by the inverse loss only, as in the
reference. Novelty ``chi(s, a) = eta * ||f(phi(s), a) - phi(s')||^2``, summed over features.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import torch
from torch import nn
from torch.nn import functional as F

from ..images import image_to_nchw


@dataclass
class ICMConfig:
    obs: str = "auto"  # state | image | both | auto (both when the data has images)
    encoder_hidden: int = 120  # vector encoder width (= feature size for vector observations)
    conv_channels: list[int] = field(default_factory=lambda: [8, 16, 32])
    conv_kernel: int = 4
    state_embed: int = 32  # image+state: width of the state embedding joined to the conv features
    forward_hidden: int = 120  # paper: kitchen 120, maze 52, stacking 70
    inverse_hidden: int = 120
    frame_stack: int = 2  # image observations: this many consecutive views on channels
    beta: float = 0.2  # weight of the forward loss
    eta: float = 1.0  # novelty scale


class VectorEncoder(nn.Module):
    def __init__(self, state_dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(state_dim, hidden), nn.ELU())
        self.out_dim = hidden

    def forward(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.net(state)


class ImageEncoder(nn.Module):
    """Three stride-2 4x4 convolutions (channels 8/16/32) on ``(B, H, W, C)`` uint8 views, plus an
    optional state embedding."""

    def __init__(self, image_shape: tuple[int, int, int], channels: list[int], kernel: int,
                 state_dim: int = 0, state_embed: int = 32):
        super().__init__()
        h, w, c = image_shape
        layers, cin = [], c
        for cout in channels:
            # ReLU rather than ELU here: the same accuracy, and faster conv inference on a CPU
            layers += [nn.Conv2d(cin, cout, kernel, stride=2, padding=1), nn.ReLU()]
            cin = cout
        self.conv = nn.Sequential(*layers)
        with torch.no_grad():
            n = self.conv(torch.zeros(1, c, h, w)).numel()
        self.state = nn.Sequential(nn.Linear(state_dim, state_embed), nn.ELU()) if state_dim else None
        self.out_dim = n + (state_embed if state_dim else 0)

    def forward(self, state: Optional[torch.Tensor], image: torch.Tensor) -> torch.Tensor:
        feats = self.conv(image_to_nchw(image)).flatten(1)
        if self.state is not None:
            feats = torch.cat([feats, self.state(state)], dim=1)
        return feats


class ICM(nn.Module):
    def __init__(self, cfg: ICMConfig, state_dim: int, action_dim: int, *, discrete_actions: int = 0,
                 image_shape: Optional[tuple[int, int, int]] = None):
        super().__init__()
        self.cfg = cfg
        self.discrete_actions = int(discrete_actions)
        self.action_dim = self.discrete_actions or action_dim
        uses_image = cfg.obs in ("image", "both")
        if uses_image:
            if image_shape is None:
                raise ValueError(f"obs='{cfg.obs}' needs image observations")
            self.encoder = ImageEncoder(image_shape, list(cfg.conv_channels), cfg.conv_kernel,
                                        state_dim if cfg.obs == "both" else 0, cfg.state_embed)
        else:
            self.encoder = VectorEncoder(state_dim, cfg.encoder_hidden)
        f = self.encoder.out_dim
        self.forward_model = nn.Sequential(nn.Linear(f + self.action_dim, cfg.forward_hidden), nn.ELU(),
                                           nn.Linear(cfg.forward_hidden, f))
        self.inverse_model = nn.Sequential(nn.Linear(2 * f, cfg.inverse_hidden), nn.ELU(),
                                           nn.Linear(cfg.inverse_hidden, self.action_dim))

    def _action_input(self, action: torch.Tensor) -> torch.Tensor:
        if self.discrete_actions:
            return F.one_hot(action.long().view(-1), self.discrete_actions).float()
        return action.float()

    def encode(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.encoder(state, image)

    def losses(self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor,
               image: Optional[torch.Tensor] = None, next_image: Optional[torch.Tensor] = None) -> dict[str,
               torch.Tensor]:
        phi, phi_next = self.encode(state, image), self.encode(next_state, next_image)
        logits = self.inverse_model(torch.cat([phi, phi_next], dim=1))
        if self.discrete_actions:
            inv = F.cross_entropy(logits, action.long().view(-1))
        else:
            inv = F.mse_loss(logits, action.float())
        pred = self.forward_model(torch.cat([phi.detach(), self._action_input(action)], dim=1))
        # per-sample squared error summed over features; the loss is its mean (times 1/2)
        fwd = 0.5 * (pred - phi_next.detach()).pow(2).sum(dim=1).mean()
        total = (1.0 - self.cfg.beta) * inv + self.cfg.beta * fwd
        return {"loss": total, "inverse": inv, "forward": fwd}

    @torch.no_grad()
    def novelty(self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor,
                image: Optional[torch.Tensor] = None, next_image: Optional[torch.Tensor] = None) -> torch.Tensor:
        phi, phi_next = self.encode(state, image), self.encode(next_state, next_image)
        pred = self.forward_model(torch.cat([phi, self._action_input(action)], dim=1))
        return self.cfg.eta * (pred - phi_next).pow(2).sum(dim=1)


class StateNovelty(nn.Module):
    """``chi(s)``: regresses the state-action novelty from the state alone (distilled), so that
    ``chi(s, a) / chi(s)`` gives the conditional action novelty. Same encoder family as the ICM;
    predicts ``log chi`` for scale robustness."""

    def __init__(self, cfg: ICMConfig, state_dim: int, image_shape: Optional[tuple[int, int, int]] = None):
        super().__init__()
        if cfg.obs in ("image", "both"):
            self.encoder = ImageEncoder(image_shape, list(cfg.conv_channels), cfg.conv_kernel,
                                        state_dim if cfg.obs == "both" else 0, cfg.state_embed)
        else:
            self.encoder = VectorEncoder(state_dim, cfg.encoder_hidden)
        self.head = nn.Sequential(nn.Linear(self.encoder.out_dim, cfg.forward_hidden), nn.ELU(),
                                  nn.Linear(cfg.forward_hidden, 1))

    def log_novelty(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.head(self.encoder(state, image)).squeeze(1)
