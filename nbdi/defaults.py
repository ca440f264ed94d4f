"""The paper's values that several stages share, in one place: the typed configs take their
defaults from here, and the command line reads them from the configs.

* ``MAX_SKILL_LENGTH``: H, the longest NBDI skill (SPEC: H = 30); ``SPIRL_SKILL_LENGTH``: SPiRL's
  fixed skill length (10).
* ``DECISION_PERCENTILE``: decision points are the transitions whose novelty reaches this
  percentile of the training set's (the paper: about the 97th).
* ``SKILL_GAMMA``: the per-step discount of skill SAC, 0.99 per 10 steps (SPEC).
* ``SKILL_LENGTH_TABLE``: the bins of the paper's executed-skill-length table.
* ``FAMILIES``: the values that depend on the environment family: the skill model's KL weight
  alpha (SPiRL's configs), skill SAC's target divergence delta (SPEC), and whether SAC's critic
  (and flat SAC's policy) read the image views or the state alone.
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_SKILL_LENGTH = 30
SPIRL_SKILL_LENGTH = 10
DECISION_PERCENTILE = 97.0
SKILL_GAMMA = 0.99 ** 0.1
# the paper's table of executed skill lengths: 1-5, 6-10, 11-20, 21-(H-1), H
SKILL_LENGTH_TABLE = ((1, 5), (6, 10), (11, 20), (21, MAX_SKILL_LENGTH - 1), (MAX_SKILL_LENGTH, MAX_SKILL_LENGTH))


@dataclass(frozen=True)
class Family:
    """Per-family values: ``alpha`` weighs the skill posterior's KL to N(0, I); ``target_divergence``
    is skill SAC's delta, the KL to the prior that omega is tuned toward. ``sac_views``: whether
    SAC's critic, and flat SAC's own policy, read the image views where the environment has them
    (a skill policy, or one started from an offline policy, reads what its prior reads)."""

    alpha: float
    target_divergence: float
    sac_views: bool = True


FAMILIES = {
    # SPiRL's maze agents read the state (x, y, vx, vy) in their critics (SplitObsMLPCritic with the
    # views as unused observation) and in flat SAC's policy (MLPPolicy on the state); the skill
    # policy keeps the prior's conv encoder. On one fixed maze the state determines the view
    "maze": Family(alpha=1e-2, target_divergence=1.0, sac_views=False),
    "kitchen": Family(alpha=5e-4, target_divergence=5.0),
    # the stacking state is the gripper's alone: the blocks (and so the reward) are in the views only
    "stacking": Family(alpha=1e-4, target_divergence=1.0),
}

