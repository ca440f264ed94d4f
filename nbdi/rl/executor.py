"""The frozen skill decoder as the rollouts' executor: actions and termination probabilities for
all environments of a lock-step in one batched call (SPEC stage 5).

At the rollouts' batch of 8 every call is overhead-bound (a 4x4 conv on 8 views costs ~50 us of
setup for ~10 us of arithmetic). So the executor runs the decoder's layers as plain calls on
their weights (``DirectSequential.frozen``: no module dispatch, ReLUs in place), with one
concatenation of ``[z, state, view features]`` where :meth:`SkillModel.decode` makes two. The
numbers are ``decode``'s (the same kernels on the same weights, in the same order; tested).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch

from ..images import image_to_nchw


class SkillExecutor:
    """``executor(z, state, view) -> (actions, p_terminate)`` for
    :class:`~nbdi.rl.collector.SMDPCollector`, from a trained (frozen) skill model.

    ``z (E, nz)``, ``state (E, d)`` float32 and ``view (E, H, W, C)`` uint8 (ignored when the
    decoder reads no views) as NumPy arrays; the termination probability is 0 for a model
    without a termination head (SPiRL), so its skills run for ``H`` steps.
    """

    def __init__(self, model):
        self.model = model.eval()
        self.uses_images = model.dec_obs.conv is not None
        if self.uses_images:
            self.conv, self.proj = model.dec_obs.conv.frozen(), model.dec_obs.proj.frozen()
        self.mlp = model.decoder.frozen()

    def decode(self, z: torch.Tensor, state: torch.Tensor, image: Optional[torch.Tensor]):
        """Tensors in, ``(actions, termination logits or None)`` out."""
        model = self.model
        parts = [z, state]
        if self.uses_images:
            parts.append(self.proj(self.conv(image_to_nchw(image))))
        out = self.mlp(torch.cat(parts, dim=-1))
        if model.termination:
            return out[:, :model.action_dim], out[:, model.action_dim]
        return out, None

    @torch.inference_mode()
    def __call__(self, z: np.ndarray, state: np.ndarray, view: Optional[np.ndarray]):
        img = torch.from_numpy(view) if self.uses_images else None
        a, logit = self.decode(torch.from_numpy(z), torch.from_numpy(state), img)
        p = torch.sigmoid(logit).numpy() if logit is not None else np.zeros(len(z), np.float32)
        return a.numpy(), p
