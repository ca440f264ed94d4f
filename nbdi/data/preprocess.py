"""Preprocessing shared by the novelty and skill stages: the per-dimension state normaliser and
the split of a dataset's episodes into training and validation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Normaliser:
    mean: np.ndarray
    std: np.ndarray

    CLIP = 10.0  # normalised values are clipped to +-CLIP

    @classmethod
    def fit(cls, x: np.ndarray) -> "Normaliser":
        """Per-dimension mean and std, the std floored at a tenth of the median dimension's.

        Kitchen data has dimensions that the demonstrations (nearly) never move: untouched
        joints, the kettle's orientation while it is carried upright. Standardised, a 0.4 rad
        knock of such a joint by an RL agent became a 400-sigma input, the prior's output there
        was meaningless (log-std -10), and the KL to it wrecked the critic. The floor keeps
        such dimensions at their physical scale, and ``__call__`` clips what is still extreme.
        """
        std = x.std(0)
        floor = max(1e-6, 0.1 * float(np.median(std))) if std.size else 1e-6
        return cls(x.mean(0).astype(np.float32), np.maximum(std, floor).astype(np.float32))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        z = (x - self.mean) / self.std
        # np.maximum / np.minimum: np.clip's argument handling costs more than the arithmetic at
        # these sizes (the rollouts call this at every step)
        return np.minimum(np.maximum(z, -self.CLIP, out=z), self.CLIP, out=z).astype(np.float32, copy=False)

    def state_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_state_dict(cls, d: dict) -> "Normaliser":
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


def split_episodes(n_episodes: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Training and validation episode indices (sorted): a seeded permutation, at least one
    validation episode when there are two or more and ``val_fraction > 0``."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(n_episodes)
    n_val = int(round(val_fraction * n_episodes)) if n_episodes > 1 else 0
    n_val = min(max(n_val, 1 if n_episodes > 1 and val_fraction > 0 else 0), n_episodes - 1)
    return np.sort(order[n_val:]), np.sort(order[:n_val])
