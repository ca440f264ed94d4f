"""Training segments for the skill model.

NBDI mode: a segment may start at any step ``i``; its length is
``k = min(H, next decision point after i - i, steps left in the episode)`` (SPEC stage 3), and
``beta = 1`` on its last step when it ended at a decision point with ``k < H``. Sampling every
start (not only the segmentation's own skill starts) gives the model all the data. With the
cumulative-sum rule a segment's end depends on where it starts (the running sum counts from its
first step), so each start gets its own sum: at the labelled skills' starts the segments are the
labelled skills, and the model sees as many segments (and, one pass per epoch, as many steps)
as under the threshold rule, not the ~1/17 that the labelled skills alone are.

SPiRL mode: every window of exactly ``H`` steps inside an episode; no termination labels.
"""

from __future__ import annotations

import numpy as np
import torch

from ..data import DatasetError, TrajectoryDataset
from ..data.preprocess import Normaliser
from ..images import frames_to_nchw

Segments = tuple[np.ndarray, np.ndarray, np.ndarray]  # (first row, length, ended at a decision point)


def nbdi_segments(decision_point: np.ndarray, starts: np.ndarray, lengths: np.ndarray, h: int,
                  end_cut: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every row: ``(start row, length, ended_at_decision_point)`` of the segment starting there.
    ``end_cut=False`` drops the segments that the episode's end cuts short (fewer than ``H`` steps
    left and no decision point before the end): the data stops there, the skill does not end."""
    n = int(lengths.sum())
    ep_end = np.repeat(starts + lengths, lengths)  # first row after each row's episode
    # next decision point strictly after each row, within the episode (else the episode end)
    nxt = np.empty(n, dtype=np.int64)
    upcoming = n
    dp = np.asarray(decision_point, dtype=bool)
    for r in range(n - 1, -1, -1):
        if r + 1 < n and dp[r + 1] and r + 1 < ep_end[r]:
            upcoming = r + 1
        if upcoming >= ep_end[r]:
            upcoming = ep_end[r]
        nxt[r] = upcoming
    rows = np.arange(n)
    k_rule = nxt - rows
    k = np.minimum(np.minimum(h, k_rule), ep_end - rows)
    ended = (nxt < ep_end) & (k == k_rule) & (k < h)
    if not end_cut:
        keep = ended | (k == h)
        return rows[keep], k[keep], ended[keep]
    return rows, k, ended


def cumsum_segments(novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, threshold: float, h: int,
                    end_cut: bool = True, block: int = 65536) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every row: ``(start row, length, ended_by_rule)`` of the segment starting there under the
    cumulative-sum rule of :func:`nbdi.novelty.labels.segment_episode`: it ends on the first step
    whose running sum of novelty (from the segment's first step; NaN adds nothing) reaches
    ``threshold``, or at ``H``, cut by the episode's end; ``ended`` when the sum ended it before ``H``
    and before the episode's last step. ``end_cut=False`` drops the segments the episode's end cuts
    short, as :func:`nbdi_segments` does. The sums run over each row's ``H``-step window in the
    order ``segment_episode`` adds them, so the labelled skills' lengths come out bit for bit."""
    n = int(lengths.sum())
    finite = np.where(np.isfinite(novelty), np.asarray(novelty, dtype=np.float64), 0.0)
    left = np.repeat(starts + lengths, lengths) - np.arange(n)  # steps left in each row's episode
    padded = np.concatenate([finite, np.zeros(h)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, h)[:n]  # (n, H) views, no copy
    k = np.empty(n, dtype=np.int64)
    ended = np.empty(n, dtype=bool)
    steps = np.arange(h)
    for a in range(0, n, block):  # (block, H) float64 sums at a time, whatever the dataset's size
        sums = np.cumsum(windows[a:a + block], axis=1)
        inside = steps[None, :] < np.minimum(h, left[a:a + block])[:, None]
        hit = inside & (sums >= threshold)
        any_hit = hit.any(axis=1)
        first = np.where(any_hit, hit.argmax(axis=1) + 1, h + 1)  # length if the sum ended it
        by_sum = first < h
        k[a:a + block] = np.where(by_sum, first, np.minimum(h, left[a:a + block]))
        ended[a:a + block] = by_sum & (first < left[a:a + block])
    rows = np.arange(n)
    if not end_cut:
        keep = ended | (k == h)
        return rows[keep], k[keep], ended[keep]
    return rows, k, ended


def fixed_segments(starts: np.ndarray, lengths: np.ndarray, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = []
    for s, n in zip(starts.tolist(), lengths.tolist()):
        if n >= h:
            rows.append(np.arange(s, s + n - h + 1))
    rows = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    return rows, np.full(len(rows), h, dtype=np.int64), np.zeros(len(rows), dtype=bool)


class SkillData:
    """In-memory states (normalised), actions, views; batches of padded segments as tensors."""

    def __init__(self, ds: TrajectoryDataset, *, normaliser: Normaliser, use_images: bool, frame_stack: int = 2):
        obs = np.asarray(ds["observations"][...], dtype=np.float32).reshape(ds.num_transitions, -1)
        self.states = normaliser(obs)
        act = np.asarray(ds["actions"][...])
        if np.issubdtype(act.dtype, np.integer):
            raise DatasetError("the skill model needs continuous actions (found integer actions)",
                               path=ds.source, key="actions")
        self.actions = act.reshape(len(act), -1).astype(np.float32)
        self.use_images, self.frame_stack = use_images, int(frame_stack)
        if use_images and "images" not in ds:
            raise DatasetError("image observations requested but the dataset has no 'images'", path=ds.source,
                               key="images")
        self.images = np.asarray(ds["images"][...]) if use_images else None
        self.episode = ds.episode_ids()
        self.step = np.arange(ds.num_transitions) - ds.starts[self.episode]
        self.dec_conv = self.prior_conv = None  # per-row outputs of frozen conv stacks

    def set_conv_features(self, dec_conv: np.ndarray, prior_conv: np.ndarray) -> None:
        """Per-row outputs ``(N, n)`` of the decoder's and the prior's frozen conv stacks (the same
        array for both when they are the same convs): batches then carry them instead of the views,
        ``dec_conv (n_valid, n)`` for the valid steps and ``prior_conv (B, n)`` for each first step."""
        n = len(self.states)
        if dec_conv.shape[0] != n or prior_conv.shape[0] != n:
            raise ValueError(f"conv features for {dec_conv.shape[0]} / {prior_conv.shape[0]} rows, the data has {n}")
        self.dec_conv = np.ascontiguousarray(dec_conv, dtype=np.float32)
        self.prior_conv = self.dec_conv if prior_conv is dec_conv else np.ascontiguousarray(prior_conv, np.float32)

    def frames(self, idx: np.ndarray) -> list[np.ndarray]:
        """The ``frame_stack`` frames of rows ``idx`` (any shape), oldest first (an episode's first
        rows repeat their first frame)."""
        step = self.step[idx]
        return [self.images[idx - np.minimum(j, step)] for j in range(self.frame_stack - 1, -1, -1)]

    def stacked(self, idx: np.ndarray) -> np.ndarray:
        """Views of rows ``idx`` (any shape) with ``frame_stack`` frames of history on channels."""
        return np.concatenate(self.frames(idx), axis=-1)

    def batch(self, start: np.ndarray, length: np.ndarray, ended: np.ndarray, h: int) -> dict[str, torch.Tensor]:
        steps = np.arange(h)
        mask = steps[None, :] < length[:, None]
        idx = np.where(mask, start[:, None] + steps[None, :], start[:, None])
        state = self.states[idx]
        action = self.actions[idx]
        state[~mask] = 0.0
        action[~mask] = 0.0
        beta = np.zeros(mask.shape, dtype=np.float32)
        beta[np.arange(len(start))[ended], (length - 1)[ended]] = 1.0
        out = {"state": torch.from_numpy(state), "action": torch.from_numpy(action),
               "beta": torch.from_numpy(beta), "mask": torch.from_numpy(mask),
               "lengths": torch.from_numpy(length.astype(np.int64))}
        if self.dec_conv is not None:  # the valid steps' rows only, in the order of out["state"][mask]
            out["dec_conv"] = torch.from_numpy(self.dec_conv[idx[mask]])
            out["prior_conv"] = torch.from_numpy(self.prior_conv[start])
        elif self.use_images:  # the conv stacks' float inputs, of the valid steps only (see SkillModel.losses)
            out["views"] = frames_to_nchw(self.frames(idx[mask]))
            out["first_views"] = frames_to_nchw(self.frames(start))
        return out
