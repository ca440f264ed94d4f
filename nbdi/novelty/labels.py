"""Decision points and skill segmentation (SPEC stages 2-3).

Threshold rule: step ``t`` is a decision point when ``novelty[t] >= threshold``. A skill that
starts at ``i`` has length ``k = min(H, smallest j >= 1 such that i + j is a decision point)``,
cut further by the end of the episode; the next skill starts at ``i + k``. So a skill ends just
*before* the next decision point, and a new one starts there. The termination label
``beta = 1`` sits on the last step of a skill that ended at a decision point with ``k < H``;
skills capped at ``H`` or cut by the episode's end carry no positive label.

Cumulative-sum rule: a skill ends once the running sum of novelty from its first step reaches
the threshold (the step that reaches it is the skill's last step), or at ``H``; ``beta = 1`` on
that last step when the sum ended it before ``H`` and before the episode's end.

Undefined novelty (NaN: a step with no successor) never makes a decision point and adds
nothing to a running sum.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..config import require, require_choice, require_ranges
from ..defaults import DECISION_PERCENTILE, MAX_SKILL_LENGTH

SEGMENTATIONS = ("threshold", "cumsum")
# what NoveltyModel.score computes: chi(s, a) (NBDI), chi(s), chi(a|s) = chi(s, a) / chi(s), and the
# relative novelty of chi(s) along each episode (Simsek & Barto)
MEASURES = ("state_action", "state", "conditional_action", "relative_state")
LENGTH_BINS = tuple((a, a + 9) for a in range(1, MAX_SKILL_LENGTH, 10))  # (1, 10), (11, 20), (21, 30)


@dataclass
class LabelConfig:
    """How ``nbdi novelty label`` turns novelty into decision points and skills."""

    percentile: float = DECISION_PERCENTILE  # the threshold: this percentile of the data's novelty
    threshold: Optional[float] = None  # an absolute threshold instead of the percentile
    max_skill_length: int = MAX_SKILL_LENGTH  # H
    segmentation: str = "threshold"  # threshold | cumsum (see the module's docstring)

    def __post_init__(self) -> None:
        require_choice(self.segmentation, "segmentation", SEGMENTATIONS)
        require_ranges(self, at_least_one=("max_skill_length",))
        require(self.threshold is not None or 0.0 <= self.percentile <= 100.0, "percentile", "a number in [0, 100]",
                self.percentile)


@dataclass
class Segmentation:
    skill_starts: list[np.ndarray]  # per episode: start index of each skill
    skill_lengths: list[np.ndarray]  # per episode: length of each skill
    terminations: list[np.ndarray]  # per episode: (T,) int8 beta labels
    decision_points: list[np.ndarray]  # per episode: (T,) bool
    ended_by_rule: list[np.ndarray]  # per episode, per skill: ended by the novelty rule (k < H)


def segment_episode(novelty: np.ndarray, threshold: float, max_skill_length: int = MAX_SKILL_LENGTH,
                    rule: str = "threshold") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segment one episode. Returns ``(starts, lengths, beta (T,), decision_points (T,), by_rule)``."""
    if rule not in SEGMENTATIONS:
        raise ValueError(f"unknown segmentation '{rule}' (choose from {', '.join(SEGMENTATIONS)})")
    h = int(max_skill_length)
    if h < 1:
        raise ValueError(f"max skill length must be >= 1, got {max_skill_length}")
    nov = np.asarray(novelty, dtype=np.float64)
    t_len = len(nov)
    finite = np.where(np.isfinite(nov), nov, 0.0)
    dp = np.isfinite(nov) & (nov >= threshold)
    beta = np.zeros(t_len, dtype=np.int8)
    if rule == "threshold":
        # next decision point strictly after each index: nxt[i] = min{j > i : dp[j]} (or T)
        nxt = np.full(t_len + 1, t_len, dtype=np.int64)
        for t in range(t_len - 1, -1, -1):
            nxt[t] = t + 1 if t + 1 < t_len and dp[t + 1] else nxt[t + 1]

        def next_skill(i: int) -> tuple[int, bool]:
            k_rule = int(nxt[i]) - i  # steps until the next decision point (or the end)
            return min(h, k_rule, t_len - i), bool(nxt[i] < t_len and k_rule < h)
    else:
        def next_skill(i: int) -> tuple[int, bool]:
            hit = np.flatnonzero(np.cumsum(finite[i:min(t_len, i + h)]) >= threshold)
            if len(hit) and hit[0] + 1 < h and i + hit[0] + 1 < t_len:
                return int(hit[0]) + 1, True
            # capped at H, or the sum fired on the episode's last step: no next skill, no label
            return (int(hit[0]) + 1 if len(hit) and hit[0] + 1 < h else min(h, t_len - i)), False

    starts, lengths, by_rule = [], [], []
    i = 0
    while i < t_len:
        k, ended = next_skill(i)
        starts.append(i)
        lengths.append(k)
        by_rule.append(ended)
        if ended:
            beta[i + k - 1] = 1
        i += k
    return (np.asarray(starts, dtype=np.int64), np.asarray(lengths, dtype=np.int64), beta, dp,
            np.asarray(by_rule, dtype=bool))


def segment(novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, threshold: float,
            max_skill_length: int = MAX_SKILL_LENGTH, rule: str = "threshold") -> Segmentation:
    """Segment every episode of a flat per-step novelty array."""
    out = Segmentation([], [], [], [], [])
    for s, n in zip(np.asarray(starts).tolist(), np.asarray(lengths).tolist()):
        st, ln, beta, dp, br = segment_episode(novelty[s:s + n], threshold, max_skill_length, rule)
        out.skill_starts.append(st)
        out.skill_lengths.append(ln)
        out.terminations.append(beta)
        out.decision_points.append(dp)
        out.ended_by_rule.append(br)
    return out


def _skill_count(novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, threshold: float, h: int,
                 rule: str) -> int:
    return sum(len(st) for st in segment(novelty, starts, lengths, threshold, h, rule).skill_starts)


def cumsum_threshold_from_percentile(novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, percentile: float,
                                     h: int, iterations: int = 40) -> float:
    """For the cumulative-sum rule a percentile means: the threshold at which the cumulative-sum
    rule cuts the data into as many skills as the threshold rule does at that percentile (the
    same mean skill length). The ablation then differs from NBDI in where skills end, not in how
    often; the percentile of the H-step window sums would make nearly every skill run to H (on
    the maze data at 97: 2 % of skills end early, mean length 28 against NBDI's 17), which
    compares fixed-length skills instead. Found by bisection: more threshold, fewer skills."""
    target = _skill_count(novelty, starts, lengths, float(np.nanpercentile(novelty, percentile)), h, "threshold")
    finite = np.where(np.isfinite(novelty), novelty, 0.0)
    lo, hi = 0.0, float(finite.clip(min=0).sum()) + 1.0  # at hi no sum reaches it: every skill runs to H
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if _skill_count(novelty, starts, lengths, mid, h, "cumsum") > target:
            lo = mid
        else:
            hi = mid
    return hi


def summarise(seg: Segmentation, threshold: float, percentile: float | None, h: int, measure: str,
              rule: str) -> dict:
    lengths = np.concatenate(seg.skill_lengths) if seg.skill_lengths else np.zeros(0, int)
    dps = np.concatenate(seg.decision_points) if seg.decision_points else np.zeros(0, bool)
    by_rule = np.concatenate(seg.ended_by_rule) if seg.ended_by_rule else np.zeros(0, bool)
    n = max(1, len(lengths))
    bins = {f"{a}-{b}": float(((lengths >= a) & (lengths <= b)).sum() / n) for a, b in LENGTH_BINS}
    if h > LENGTH_BINS[-1][1]:
        bins[f">{LENGTH_BINS[-1][1]}"] = float((lengths > LENGTH_BINS[-1][1]).sum() / n)
    return {
        "measure": measure, "segmentation": rule, "threshold": float(threshold),
        "percentile": percentile, "max_skill_length": h,
        "transitions": int(len(dps)), "decision_points": int(dps.sum()),
        "decision_point_fraction": float(dps.mean()) if len(dps) else 0.0,
        "skills": int(len(lengths)), "mean_skill_length": float(lengths.mean()) if len(lengths) else 0.0,
        "skills_shorter_than_H": float((lengths < h).sum() / n),
        "skills_ended_at_decision_point": float(by_rule.sum() / n),
        "skill_length_bins": bins,
    }


def label_decision_points(novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, cfg: LabelConfig,
                          measure: str = "state_action") -> tuple[Segmentation, dict]:
    """Decision points and skills of every episode of a flat per-step ``novelty`` array, as
    ``cfg`` says: the threshold (absolute, or the percentile of the novelty; for the cumsum rule,
    the sum at which it makes as many skills as the threshold rule at that percentile), the
    segmentation, and its summary."""
    h = cfg.max_skill_length
    percentile = None
    if cfg.threshold is not None:
        threshold = float(cfg.threshold)
    else:
        percentile = float(cfg.percentile)
        if cfg.segmentation == "cumsum":
            threshold = cumsum_threshold_from_percentile(novelty, starts, lengths, percentile, h)
        else:
            threshold = float(np.nanpercentile(novelty, percentile))
    seg = segment(novelty, starts, lengths, threshold, h, cfg.segmentation)
    return seg, summarise(seg, threshold, percentile, h, measure, cfg.segmentation)
