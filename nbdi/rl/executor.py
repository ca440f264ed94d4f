"""The frozen skill decoder as the rollouts' executor: actions and termination probabilities for
all environments of a lock-step in one batched call (SPEC stage 5).

The decoder is frozen during RL, so its forward pass is flattened once into a list of plain
function calls on its (detached) weights: conv, ReLU, ..., projection, one concatenation of
``[z, state, features]``, then the MLP. At the rollouts' batch of 8 every call is overhead-bound
(a 4x4 conv on 8 views costs ~50 us of setup for ~10 us of arithmetic), so module dispatch, the
second concatenation of the model's ``decode`` and the out-of-place ReLUs are a large part of
the cost. The numbers are those of :meth:`SkillModel.decode` (the same kernels on the same
weights, in the same order; tested).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..images import image_to_nchw


def _layers(seq: nn.Module, where: str) -> list[tuple[str, tuple]]:
    """``seq``'s layers as ``(kind, arguments)``; only Linear, Conv2d, ReLU and Flatten."""
    out = []
    for layer in seq:
        if type(layer) is nn.Linear:
            out.append(("linear", (layer.weight.detach(), None if layer.bias is None else layer.bias.detach())))
        elif type(layer) is nn.Conv2d and layer.padding_mode == "zeros":
            out.append(("conv", (layer.weight.detach(), None if layer.bias is None else layer.bias.detach(),
                                 layer.stride, layer.padding, layer.dilation, layer.groups)))
        elif type(layer) is nn.ReLU:
            out.append(("relu", ()))
        elif type(layer) is nn.Flatten and layer.start_dim == 1 and layer.end_dim == -1:
            out.append(("flatten", ()))
        else:
            raise TypeError(f"{where}: no frozen form for the layer {layer}")
    return out


def _run(layers, x: torch.Tensor) -> torch.Tensor:
    for kind, args in layers:
        if kind == "linear":
            x = F.linear(x, *args)
        elif kind == "relu":
            x = x.relu_()  # each input is a fresh output of the layer before: nothing else reads it
        elif kind == "conv":
            x = F.conv2d(x, *args)
        else:
            x = x.flatten(1)
    return x


class SkillExecutor:
    """``executor(z, state, view) -> (actions, p_terminate)`` for
    :class:`~nbdi.rl.collector.SMDPCollector`, from a trained (frozen) skill model.

    ``z (E, nz)``, ``state (E, d)`` float32 and ``view (E, H, W, C)`` uint8 (ignored when the
    decoder reads no views) as NumPy arrays; the termination probability is 0 for a model
    without a termination head (SPiRL), so its skills run for ``H`` steps.
    """

    def __init__(self, model):
        self.model = model.eval()
        enc = model.dec_obs
        self.uses_images = enc.conv is not None
        self.conv = _layers(enc.conv, "decoder views") if self.uses_images else []
        self.proj = _layers(enc.proj, "decoder view projection") if self.uses_images else []
        self.mlp = _layers(model.decoder, "decoder")
        self.action_dim, self.termination = model.action_dim, model.termination

    def decode(self, z: torch.Tensor, state: torch.Tensor, image: Optional[torch.Tensor]):
        """Tensors in, ``(actions, termination logits or None)`` out."""
        parts = [z, state]
        if self.uses_images:
            parts.append(_run(self.proj, _run(self.conv, image_to_nchw(image))))
        out = _run(self.mlp, torch.cat(parts, dim=-1))
        if self.termination:
            return out[:, :self.action_dim], out[:, self.action_dim]
        return out, None

    @torch.inference_mode()
    def __call__(self, z: np.ndarray, state: np.ndarray, view: Optional[np.ndarray]):
        img = torch.from_numpy(view) if self.uses_images else None
        a, logit = self.decode(torch.from_numpy(z), torch.from_numpy(state), img)
        p = torch.sigmoid(logit).numpy() if logit is not None else np.zeros(len(z), np.float32)
        return a.numpy(), p
