"""Network pieces shared by the skill model and SAC: MLPs run as direct calls, the observation
encoder (state, optionally joined by conv features of the stacked views), diagonal Gaussians
(the log-std bounds, a reparameterised draw, their KL)."""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .images import image_to_nchw

Array = torch.Tensor | np.ndarray

# every diagonal Gaussian head (posterior, prior, SAC policy) clamps its log-std to this range
LOGSTD_MIN, LOGSTD_MAX = -10.0, 2.0


def gaussian_head(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(mu, logstd)`` from a head's ``[mu, raw log-std]`` output, the log-std clamped."""
    mu, logstd = out.chunk(2, dim=-1)
    return mu, logstd.clamp(LOGSTD_MIN, LOGSTD_MAX)


def gaussian_sample(mu: Array, logstd: Array, noise: Array) -> Array:
    """``mu + exp(logstd) * noise``: a draw of the Gaussian for standard-normal ``noise``
    (tensors, or NumPy arrays)."""
    std = np.exp(logstd) if isinstance(logstd, np.ndarray) else logstd.exp()
    return mu + std * noise


def _as_call(layer: nn.Module, inplace: bool):
    """``(function, arguments)`` that compute ``layer(x)`` as ``function(x, *arguments)``;
    ``inplace``: ``x`` is a fresh output nothing else reads, so a ReLU may overwrite it."""
    kind = type(layer)
    if kind is nn.Linear:
        return F.linear, (layer.weight, layer.bias)
    if kind is nn.Conv2d and layer.padding_mode == "zeros" and not isinstance(layer.padding, str):
        return F.conv2d, (layer.weight, layer.bias, layer.stride, layer.padding, layer.dilation, layer.groups)
    if kind is nn.ReLU:
        return (torch.relu_ if inplace else torch.relu), ()
    if kind is nn.Flatten:
        return torch.flatten, (layer.start_dim, layer.end_dim)
    return layer, ()


class DirectSequential(nn.Sequential):
    """An ``nn.Sequential`` whose forward calls its layers' functions directly.

    A module call's hooks and dispatch are a large part of a small network's time at the
    rollouts' batch of 8 (a frozen decoder: 6 hidden layers and a conv encoder). Linear, Conv2d,
    ReLU and Flatten run as ``F.linear``, ``F.conv2d``, ``torch.relu`` (in place without
    autograd) and ``torch.flatten``: the same kernels on the same parameters, so the same numbers
    and ``state_dict`` keys as a plain ``nn.Sequential``; any other layer is called as a module.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._run(self._calls(inplace=not torch.is_grad_enabled()), x)

    def _calls(self, inplace: bool) -> list:
        """The layers' ``(function, arguments)``. ``inplace`` (no autograd, so nothing keeps a
        layer's output): a ReLU right after a Linear or Conv2d overwrites that layer's fresh
        output; never the caller's input, nor a view of it (Flatten)."""
        calls, fresh = [], False
        for layer in self._modules.values():
            calls.append(_as_call(layer, inplace and fresh))
            fresh = type(layer) in (nn.Linear, nn.Conv2d)
        return calls

    @staticmethod
    def _run(calls, x: torch.Tensor) -> torch.Tensor:
        for fn, args in calls:
            x = fn(x, *args)
        return x

    def frozen(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """The forward pass for inference without autograd, with the calls looked up once and
        the weights detached (the rollouts' frozen decoder). It reads the parameters' current values,
        but not parameters replaced later."""
        calls = [(fn, tuple(a.detach() if isinstance(a, torch.Tensor) else a for a in args))
                 for fn, args in self._calls(inplace=True)]
        return lambda x: self._run(calls, x)


def mlp(inp: int, hidden: int, layers: int, out: int) -> nn.Sequential:
    mods, d = [], inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out))
    return DirectSequential(*mods)


class ObsEncoder(nn.Module):
    """State vector, optionally joined by conv features of the (stacked) view."""

    def __init__(self, state_dim: int, image_shape: Optional[tuple[int, int, int]], channels: list[int],
                 image_features: int):
        super().__init__()
        self.state_dim = state_dim
        self.conv = None
        self.out_dim = state_dim
        if image_shape is not None:
            h, w, c = image_shape
            layers, cin = [], c
            for cout in channels:
                layers += [nn.Conv2d(cin, cout, 4, stride=2, padding=1), nn.ReLU()]
                cin = cout
            self.conv = DirectSequential(*layers, nn.Flatten())
            with torch.no_grad():
                n = self.conv(torch.zeros(1, c, h, w)).shape[1]
            self.proj = DirectSequential(nn.Linear(n, image_features), nn.ReLU())
            self.out_dim = state_dim + image_features

    def forward(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> torch.Tensor:
        if self.conv is None:
            return state
        return self.from_conv(state, self.conv_features(image))

    def conv_features(self, image: torch.Tensor) -> torch.Tensor:
        """The flattened conv stack's output ``(..., n)`` for uint8 views ``(..., H, W, C)``."""
        img = image_to_nchw(image.reshape(-1, *image.shape[-3:]))
        return self.conv(img).reshape(*image.shape[:-3], -1)

    def from_conv(self, state: torch.Tensor, conv_feats: torch.Tensor) -> torch.Tensor:
        """The encoder's output from the state and the conv stack's output (computed, or cached)."""
        return torch.cat([state, self.proj(conv_feats)], dim=-1)

    def conv_parameters(self) -> list[nn.Parameter]:
        """The conv stack's parameters (none for a state-only encoder)."""
        return [] if self.conv is None else list(self.conv.parameters())


def gaussian_kl(mu_q: torch.Tensor, logstd_q: torch.Tensor, mu_p: torch.Tensor, logstd_p: torch.Tensor) -> torch.Tensor:
    """KL(q || p) of diagonal Gaussians, summed over the last dimension."""
    var_q, var_p = (2 * logstd_q).exp(), (2 * logstd_p).exp()
    return (logstd_p - logstd_q + (var_q + (mu_q - mu_p) ** 2) / (2 * var_p) - 0.5).sum(-1)
