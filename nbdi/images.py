"""Image tensors for the networks: the agent-centred views are stored as (B, H, W, C) bytes."""

from __future__ import annotations

import numpy as np
import torch


def image_to_nchw(image: torch.Tensor) -> torch.Tensor:
    """(B, H, W, C) views -> a new float tensor in [-0.5, 0.5], shaped (B, C, H, W).

    The scaling runs in place on a dense copy, and the result is the permuted view of it, i.e.
    a channels-last tensor, which oneDNN's convolutions take directly (fastest of the layouts
    tried here for the conv encoders' forward and backward passes).
    """
    x = image.to(torch.float32, copy=True)
    return x.div_(255.0).sub_(0.5).permute(0, 3, 1, 2)


def frames_to_nchw(frames: list[np.ndarray]) -> torch.Tensor:
    """The stacked view of ``frames`` (each ``(B, H, W, C)`` uint8, oldest first) as
    :func:`image_to_nchw` gives it for ``np.concatenate(frames, axis=-1)``, bit for bit (tested), but
    written in one pass per frame straight into the float tensor: no uint8 stack and no separate
    cast, a third of the memory traffic (the skill fit's batches of ~3,000 stacked maze views)."""
    b, h, w, c = frames[0].shape
    out = torch.empty(b, h, w, c * len(frames))
    for k, frame in enumerate(frames):
        torch.div(torch.from_numpy(frame), 255.0, out=out[..., k * c:(k + 1) * c])
    return out.sub_(0.5).permute(0, 3, 1, 2)
