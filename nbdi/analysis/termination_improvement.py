"""Termination improvement (Sutton, Precup & Singh, 1999), computed exactly on a grid maze.

Options come from the demonstrations: trajectory ``j`` gives option ``o_j`` whose initiation set
is the set of states it visits (where it took an action) and whose policy follows that
trajectory from the state where the option starts, for ``option_length`` steps (3 in the paper),
or until the trajectory ends or the task's goal is reached.

For each goal ``g`` (a task: reward 1 on reaching ``g``, which is terminal), the meta-policy
``mu`` picks uniformly among the options available in a state. Its value on the semi-MDP is
found exactly by solving the linear system

    V(s) = sum_o mu(o|s) [ R(s,o) + gamma^k(s,o) (1 - done(s,o)) V(s'(s,o)) ],

and ``Q(s,o) = R(s,o) + gamma^k (1 - done) V(s')``. Termination improvement occurs for the option
being executed in ``s`` when ``V(s) > Q(s,o)``: stopping it and choosing again is better. The
map is, per state, the fraction of (goal, available option) pairs where it occurs. A state with a
single available option has ``V = Q`` and never counts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass
class OptionTable:
    """All (state, option) pairs with their paths, vectorised."""

    state: np.ndarray  # (P,) state where the option starts
    option: np.ndarray  # (P,) option index (trajectory)
    path: np.ndarray  # (P, K) states after each step, -1 after the option stops
    n_states: int

    @classmethod
    def from_trajectories(cls, trajectories: Sequence[Sequence[int]], n_states: int,
                          option_length: int = 3) -> "OptionTable":
        """``trajectories``: state sequences ``(T+1,)`` (the last state has no action)."""
        states, options, paths = [], [], []
        k = option_length
        for j, traj in enumerate(trajectories):
            traj = np.asarray(traj, dtype=np.int64)
            t_len = len(traj) - 1
            if t_len < 1:
                continue
            _, first = np.unique(traj[:-1], return_index=True)  # each visited state once
            padded = np.concatenate([traj, np.full(k, -1)])
            idx = first[:, None] + 1 + np.arange(k)[None, :]
            states.append(traj[first])
            options.append(np.full(len(first), j))
            paths.append(padded[idx])
        if not states:
            raise ValueError("no trajectory with at least one step")
        return cls(np.concatenate(states), np.concatenate(options), np.concatenate(paths), n_states)

    def options_per_state(self) -> np.ndarray:
        return np.bincount(self.state, minlength=self.n_states)


@dataclass
class GoalEvaluation:
    goal: int
    value: np.ndarray  # (n_states,) V^mu, 0 where no option applies
    q: np.ndarray  # (P,) Q^mu(s, o) per pair of the table
    improvement: np.ndarray  # (P,) bool, V(s) > Q(s, o)


def evaluate_goal(table: OptionTable, goal: int, gamma: float = 0.95, tol: float = 1e-9) -> GoalEvaluation:
    n, k = table.n_states, table.path.shape[1]
    path = table.path
    valid = path >= 0
    hit = (path == goal) & valid
    reached = hit.any(axis=1)
    first_hit = np.where(reached, hit.argmax(axis=1), k)
    steps = np.where(reached, first_hit + 1, valid.sum(axis=1))  # option duration
    last = path[np.arange(len(path)), np.maximum(steps - 1, 0)]
    reward = np.where(reached, gamma ** (steps - 1), 0.0)  # reward 1 on the step entering g
    discount = np.where(reached, 0.0, gamma ** steps)
    active = table.state != goal  # the goal is terminal: no decisions there
    counts = np.bincount(table.state[active], minlength=n).astype(np.float64)
    mu = np.where(active, 1.0 / np.maximum(counts[table.state], 1.0), 0.0)
    r_mu = np.bincount(table.state, weights=mu * reward, minlength=n)
    p_mu = np.zeros((n, n))
    np.add.at(p_mu, (table.state, np.where(reached, 0, last)), mu * discount)
    value = np.linalg.solve(np.eye(n) - p_mu, r_mu)
    q = reward + discount * value[np.where(reached, 0, last)]
    improvement = active & (value[table.state] > q + tol)
    return GoalEvaluation(goal, value, q, improvement)


def termination_improvement_map(table: OptionTable, goals: Sequence[int], gamma: float = 0.95) -> np.ndarray:
    """Per state, the fraction of (goal, available option) pairs with termination improvement;
    NaN where no option applies."""
    hits = np.zeros(table.n_states)
    pairs = np.zeros(table.n_states)
    for g in goals:
        ev = evaluate_goal(table, int(g), gamma)
        active = table.state != g
        hits += np.bincount(table.state, weights=ev.improvement.astype(float), minlength=table.n_states)
        pairs += np.bincount(table.state[active], minlength=table.n_states)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(pairs > 0, hits / pairs, np.nan)
