"""Count-based novelties on discrete states and actions (the paper's section 4.2 study).

With ``N(s)`` the number of times state ``s`` was left by some action in the data and
``N(s, a)`` the number of times action ``a`` was taken in ``s``:

- state novelty             ``chi(s)   = 1 / N(s)``
- conditional action novelty ``chi(a|s) = N(s) / N(s, a)``
- state-action novelty       ``chi(s,a) = 1 / N(s, a) = chi(s) * chi(a|s)``  (the product the
  paper's Eq. decomposes; NBDI's ICM estimates it in continuous spaces)

Pairs never seen have infinite novelty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

MEASURES = ("state", "conditional_action", "state_action")


@dataclass
class CountNovelty:
    state_action_counts: np.ndarray  # (n_states, n_actions)

    @classmethod
    def fit(cls, trajectories: Iterable[tuple[Sequence[int], Sequence[int]]], n_states: int,
            n_actions: int) -> "CountNovelty":
        """``trajectories``: ``(states (T+1,) or (T,), actions (T,))`` pairs; state ``t`` is
        paired with action ``t`` (a final state with no action is not counted)."""
        counts = np.zeros((n_states, n_actions), dtype=np.int64)
        for states, actions in trajectories:
            actions = np.asarray(actions, dtype=np.int64)
            states = np.asarray(states, dtype=np.int64)[: len(actions)]
            np.add.at(counts, (states, actions), 1)
        return cls(counts)

    @property
    def state_counts(self) -> np.ndarray:
        return self.state_action_counts.sum(axis=1)

    def table(self, measure: str) -> np.ndarray:
        """``(n_states, n_actions)`` novelty of every pair (``chi(s)`` broadcast over actions)."""
        n_sa = self.state_action_counts.astype(np.float64)
        n_s = n_sa.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            if measure == "state":
                out = np.broadcast_to(1.0 / n_s, n_sa.shape).copy()
            elif measure == "conditional_action":
                out = n_s / n_sa
            elif measure == "state_action":
                out = 1.0 / n_sa
            else:
                raise ValueError(f"unknown novelty measure '{measure}' (choose from {MEASURES})")
        return np.where(np.isnan(out), np.inf, out)

    def score(self, states: Sequence[int], actions: Sequence[int], measure: str = "state_action") -> np.ndarray:
        """Novelty of each transition ``(s_t, a_t)``."""
        actions = np.asarray(actions, dtype=np.int64)
        states = np.asarray(states, dtype=np.int64)[: len(actions)]
        return self.table(measure)[states, actions]

    def cell_means(self, measure: str) -> np.ndarray:
        """Per state, the mean novelty over that state's transitions in the data
        (``sum_a N(s,a) chi(s,a) / N(s)``); NaN where the state was never left.

        For ``conditional_action`` this is the number of distinct actions taken in ``s``; for
        ``state`` it is ``chi(s)`` itself."""
        n_sa = self.state_action_counts.astype(np.float64)
        n_s = n_sa.sum(axis=1)
        table = self.table(measure)
        weighted = np.where(n_sa > 0, n_sa * np.where(np.isfinite(table), table, 0.0), 0.0).sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(n_s > 0, weighted / n_s, np.nan)
