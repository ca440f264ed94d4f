"""Relative novelty (Simsek & Barto, 2004): a state where the agent moves from familiar to
unfamiliar ground scores high.

The novelty of a state is ``N(s) ** exponent`` (Simsek & Barto: ``exponent = -1/2``), with
``N(s)`` its visit count over all trajectories. The relative novelty of step ``t`` of a trajectory
is the mean novelty of the ``n_lag`` states after it (``t+1 .. t+n_lag``) divided by the mean
novelty of the ``n_lag`` states before it (``t-n_lag .. t-1``). As in the original, it is only
defined where both windows are full; elsewhere it is NaN.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def visit_counts(trajectories: Sequence[Sequence[int]], n_states: int) -> np.ndarray:
    counts = np.zeros(n_states, dtype=np.int64)
    for states in trajectories:
        np.add.at(counts, np.asarray(states, dtype=np.int64), 1)
    return counts


def state_novelty(counts: np.ndarray, exponent: float = -0.5) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(counts > 0, counts.astype(np.float64) ** exponent, np.inf)


def relative_novelty_along(novelty: np.ndarray, n_lag: int) -> np.ndarray:
    """Relative novelty of every step of one trajectory given the novelty of its states in order
    (counts, or a learnt chi(s) on continuous data): NaN where a window is incomplete."""
    nov = np.asarray(novelty, dtype=np.float64)
    n = len(nov)
    out = np.full(n, np.nan)
    if n_lag < 1:
        raise ValueError(f"n_lag must be >= 1, got {n_lag}")
    if n < 2 * n_lag + 1:
        return out
    csum = np.concatenate([[0.0], np.cumsum(nov)])
    t = np.arange(n_lag, n - n_lag)
    before = (csum[t] - csum[t - n_lag]) / n_lag
    after = (csum[t + n_lag + 1] - csum[t + 1]) / n_lag
    out[t] = after / before
    return out


def relative_novelty_scores(states: Sequence[int], novelty: np.ndarray, n_lag: int) -> np.ndarray:
    """Scores for every step of one trajectory of states, NaN where a window is incomplete."""
    return relative_novelty_along(novelty[np.asarray(states, dtype=np.int64)], n_lag)
