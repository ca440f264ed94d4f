"""Transitions ``(s, a, s')`` from a trajectory dataset, as torch tensors for the ICM.

Everything the ICM reads is held in memory (states, actions, views as uint8). Image
observations are ``frame_stack`` consecutive views stacked on channels, oldest first, repeating
the episode's first view where the history is shorter; the dataset stores one view per step.
The last step of an episode pairs with the dataset's final observation when it has one.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch

from ..data import DatasetError, TrajectoryDataset
from ..data.preprocess import Normaliser


def discrete_action_count(actions: np.ndarray) -> int:
    """Number of discrete actions (``max + 1``) for integer actions, 0 for continuous ones."""
    if np.issubdtype(actions.dtype, np.integer):
        return int(actions.max()) + 1
    return 0


class TransitionData:
    """In-memory transitions of a dataset: rows ``t`` paired with ``t + 1`` (or the final
    observation), with states normalised by ``normaliser`` (None: the raw states, as flat SAC reads
    them)."""

    def __init__(self, ds: TrajectoryDataset, *, use_images: bool, frame_stack: int,
                 normaliser: Optional[Normaliser], with_final: bool = True):
        self.ds = ds
        self.use_images = use_images
        self.frame_stack = int(frame_stack)
        if use_images and "images" not in ds:
            raise DatasetError("image observations requested but the dataset has no 'images' key",
                               path=ds.source, key="images")
        obs = np.asarray(ds["observations"][...], dtype=np.float32)
        if normaliser is None:
            def normaliser(x: np.ndarray) -> np.ndarray:
                return np.asarray(x, np.float32)
        self.states = normaliser(obs.reshape(len(obs), -1))
        actions = np.asarray(ds["actions"][...])
        self.actions = actions.reshape(len(actions), -1) if actions.ndim > 1 else actions.reshape(-1, 1)
        if not np.issubdtype(self.actions.dtype, np.integer):
            self.actions = self.actions.astype(np.float32)
        self.images = np.asarray(ds["images"][...]) if use_images else None
        n, e = len(obs), ds.num_episodes
        self.n = n
        self.episode = ds.episode_ids()
        self.step = np.arange(n) - ds.starts[self.episode]
        last = ds.starts + ds.lengths - 1
        self.is_last = np.zeros(n, dtype=bool)
        self.is_last[last] = True
        has_final = with_final and "observations" in ds.final and (not use_images or "images" in ds.final)
        self.has_final = bool(has_final)
        if has_final:
            fin = np.asarray(ds.final["observations"], dtype=np.float32).reshape(e, -1)
            self.states = np.concatenate([self.states, normaliser(fin)])
            if use_images:
                self.images = np.concatenate([self.images, np.asarray(ds.final["images"])])
        # the row of s' for each row: t + 1, or the final observation's row N + e
        self.next_row = np.arange(1, n + 1)
        self.next_row[last] = n + np.arange(e) if has_final else -1

    def valid_rows(self, episodes: Optional[np.ndarray] = None) -> np.ndarray:
        ok = self.next_row >= 0
        if episodes is not None:
            ok &= np.isin(self.episode, episodes)
        return np.flatnonzero(ok)

    def _stacked(self, rows: np.ndarray, is_next: bool) -> np.ndarray:
        """Views ``(B, H, W, 3k)`` for rows (``is_next``: the rows of s')."""
        k = self.frame_stack
        if is_next:
            # s' = step t+1 of the same episode (or the final view): its history is t+1-j
            base = rows  # the row of s
            cur = self.next_row[rows]
            step_next = self.step[base] + 1
            parts = []
            for j in range(k - 1, -1, -1):
                back = np.minimum(j, step_next)
                idx = np.where(back == 0, cur, base - (back - 1))
                parts.append(self.images[idx])
            return np.concatenate(parts, axis=-1)
        step = self.step[rows]
        parts = [self.images[rows - np.minimum(j, step)] for j in range(k - 1, -1, -1)]
        return np.concatenate(parts, axis=-1)

    def batch(self, rows: np.ndarray) -> dict[str, torch.Tensor]:
        out = {"state": torch.from_numpy(self.states[rows]),
               "action": torch.from_numpy(np.ascontiguousarray(self.actions[rows])),
               "next_state": torch.from_numpy(self.states[self.next_row[rows]])}
        if self.use_images:
            out["image"] = torch.from_numpy(self._stacked(rows, False))
            out["next_image"] = torch.from_numpy(self._stacked(rows, True))
        return out


def no_transitions(ds: TrajectoryDataset, episodes: np.ndarray, where: str) -> DatasetError:
    """The error of a stage that learns from (s, a, s') transitions and found none in ``episodes``."""
    longest = int(ds.lengths[episodes].max()) if len(episodes) else 0
    return DatasetError(f"no (s, a, s') transition in the {where}: a transition needs the next observation (an "
                        f"episode of at least 2 steps, or 1 with its final observation), and the longest has {longest} "
                        "step(s)", path=ds.source)
