"""A replay buffer of (semi-)MDP transitions in preallocated NumPy arrays.

Fields per transition: ``state``, ``action`` (an action or a skill z), ``reward`` (the discounted
sum over the skill), ``k`` (steps the choice ran), ``done`` (a true terminal), ``next_state``,
and with image observations ``image`` / ``next_image`` (uint8). Skill SAC also stores the frozen
prior's outputs at both states (``prior_mu`` ...): the prior never changes, so computing it once
per transition instead of once per sampled batch saves a conv net and a 6-layer MLP per update.
Saved and loaded with the run's checkpoints (only the filled rows are written).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import torch

from ..io import atomic_path


class ReplayBuffer:
    def __init__(self, capacity: int, state_dim: int, action_dim: int,
                 image_shape: Optional[tuple[int, int, int]] = None, prior_dim: int = 0):
        self.capacity = int(capacity)
        spec = {"state": ((state_dim,), np.float32), "next_state": ((state_dim,), np.float32),
                "action": ((action_dim,), np.float32), "reward": ((), np.float32), "k": ((), np.float32),
                "done": ((), np.float32)}
        if image_shape is not None:
            spec["image"] = (tuple(image_shape), np.uint8)
            spec["next_image"] = (tuple(image_shape), np.uint8)
        if prior_dim:
            for name in ("prior_mu", "prior_logstd", "next_prior_mu", "next_prior_logstd"):
                spec[name] = ((prior_dim,), np.float32)
        self.spec = spec
        self.data = {k: np.zeros((self.capacity, *shape), dtype) for k, (shape, dtype) in spec.items()}
        self.ptr = 0  # next row to write
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, batch: dict[str, np.ndarray]) -> None:
        """Append ``n`` transitions (every field of ``spec``, leading dimension ``n``)."""
        missing = set(self.spec) - set(batch)
        if missing:
            raise KeyError(f"replay buffer: transition fields missing: {sorted(missing)}")
        n = len(batch["reward"])
        if n == 0:
            return
        rows = (self.ptr + np.arange(n)) % self.capacity
        for k, arr in self.data.items():
            arr[rows] = batch[k]
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = int(min(self.capacity, self.size + n))

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        idx = rng.integers(0, self.size, size=batch_size)
        return {k: torch.from_numpy(arr[idx]) for k, arr in self.data.items()}

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> None:
        """Filled rows, in insertion order of the ring (oldest first), atomically."""
        order = (np.arange(self.size) + (self.ptr if self.size == self.capacity else 0)) % self.capacity
        with atomic_path(path, suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **{k: arr[order] for k, arr in self.data.items()}, capacity=self.capacity)

    def load(self, path: str | Path) -> None:
        with np.load(path) as z:
            n = len(z["reward"])
            if n > self.capacity:
                raise ValueError(f"{path}: {n} transitions do not fit a buffer of {self.capacity}")
            for k, arr in self.data.items():
                if k not in z:
                    raise KeyError(f"{path}: replay field '{k}' missing")
                arr[:n] = z[k]
            self.size, self.ptr = n, n % self.capacity
