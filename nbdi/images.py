"""Image tensors for the networks: the agent-centred views are stored as (B, H, W, C) bytes."""

from __future__ import annotations

import torch


def image_to_nchw(image: torch.Tensor) -> torch.Tensor:
    """(B, H, W, C) views -> a new float tensor in [-0.5, 0.5], shaped (B, C, H, W).

    The scaling runs in place on a dense copy, and the result is the permuted view of it, i.e.
    a channels-last tensor, which oneDNN's convolutions take directly (fastest of the layouts
    tried here for the conv encoders' forward and backward passes).
    """
    x = image.to(torch.float32, copy=True)
    return x.div_(255.0).sub_(0.5).permute(0, 3, 1, 2)
