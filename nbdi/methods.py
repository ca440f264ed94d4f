"""The methods ``nbdi rl --method NAME`` and ``nbdi pipeline`` run, one registry entry each.

A method is three decisions, and nothing else: how the demonstrations are *labelled* (which
novelty measure, which segmentation rule, which percentile), how the *skill model* is fit (mode
and length H), and how a skill *ends at run time* (its termination head, its fixed length, or the
novelty module on the transition just taken). Flat methods have no skill model; they say what they
add to SAC (an intrinsic reward). Every method runs the same code: the pipeline plans its label,
skill and rl stages from the entry (methods that share a stage run it once: ``nbdi``,
``sac-novelty`` and ``nbdi-notermdistr`` NBDI's labels, ``nbdi-notermdistr`` and ``spirl-fixed-30``
their skill model), and ``nbdi rl`` reads the entry to build its agent. A new method is a new entry
here (plus, for a new kind of labels or run-time termination, the code that computes it in its
stage).

The entries are the paper's methods, baselines and ablations (section 5 and the appendix):

* ``sac`` (flat SAC), ``sac-novelty`` (flat SAC + the ICM's novelty as an intrinsic reward),
  ``bc-sac`` and ``iql-sac`` (flat SAC from an offline BC / IQL policy, with a KL penalty to it);
* ``spirl`` (fixed H = 10) and ``spirl-fixed-K`` (K in 20, 22, 25, 26, 30; the paper's avg-fixed
  lengths: 26 maze, 25 kitchen, 22 stacking);
* ``nbdi`` (chi(s, a), threshold rule, the pipeline's percentile, termination head), and its
  ablations ``nbdi-state`` (chi(s)), ``nbdi-action`` (chi(a|s) = chi(s, a) / chi(s)),
  ``nbdi-cumsum`` (cumulative-sum rule), ``nbdi-pP`` (percentile P in 90, 95, 97, 99) and
  ``nbdi-notermdistr`` (skills learnt without termination, SPiRL's model at NBDI's H = 30: the
  novelty module ends a skill at run time, so the skill space was not learnt with terminated skills,
  which is what the paper's ablation removes);
* ``nbdi-fixed`` (the control that isolates where skills end: NBDI's own skill model, from the same
  fit as ``nbdi``, with its termination head ignored, so every skill runs H = 30 steps);
* ``relative-novelty`` (decision points from Simsek & Barto's relative novelty of chi(s) along each
  demonstration).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from .defaults import MAX_SKILL_LENGTH

AGENTS = ("flat", "skills")
TERMINATIONS = ("head", "horizon", "novelty")
OFFLINE_ALGOS = ("bc", "iql")  # `nbdi offline fit --algo` (nbdi/rl/offline.py)


@dataclass(frozen=True)
class Method:
    """One registry entry. ``percentile`` / ``skill_length`` None: the pipeline's label percentile
    and the mode's H (30 nbdi, 10 spirl)."""

    name: str
    summary: str
    label: str = ""  # its name in tables and legends (the paper's); default: the name
    agent: str = "skills"  # flat: SAC on actions | skills: SAC on the skills z of a skill model
    skill_mode: str = "nbdi"  # the skill model: nbdi (variable length, termination head) | spirl (fixed H)
    # nbdi-mode labels: the novelty that makes decision points (nbdi.novelty.labels.MEASURES)
    measure: str = "state_action"
    segmentation: str = "threshold"  # threshold | cumsum (nbdi.novelty.labels)
    percentile: Optional[float] = None
    skill_length: Optional[int] = None
    termination: str = "head"  # head | horizon (fixed length) | novelty (the ICM on the last transition)
    intrinsic_novelty: bool = False  # flat: the ICM's novelty of each transition added to the reward
    # flat: SAC starts from a policy learnt offline on the demonstrations (bc | iql, nbdi/rl/offline.py)
    # and is penalised by its KL to it
    offline: str = ""

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", self.name)
        if self.agent not in AGENTS:
            raise ValueError(f"method {self.name}: agent must be one of {AGENTS}, got '{self.agent}'")
        if self.offline and self.offline not in OFFLINE_ALGOS:
            raise ValueError(f"method {self.name}: offline must be one of {OFFLINE_ALGOS}, got '{self.offline}'")
        if self.termination not in TERMINATIONS:
            raise ValueError(f"method {self.name}: termination must be one of {TERMINATIONS}, "
                             f"got '{self.termination}'")
        if self.uses_skills and self.termination == "head" and self.skill_mode != "nbdi":
            raise ValueError(f"method {self.name}: termination 'head' needs nbdi-mode skills (a {self.skill_mode} "
                             "model has no termination head); use horizon or novelty")

    @property
    def uses_skills(self) -> bool:
        return self.agent == "skills"

    @property
    def uses_labels(self) -> bool:
        """Needs decision-point labels: an nbdi-mode skill model."""
        return self.uses_skills and self.skill_mode == "nbdi"

    @property
    def uses_novelty_at_run_time(self) -> bool:
        """Needs the novelty module (and its labels' threshold) while it acts."""
        return self.intrinsic_novelty or self.termination == "novelty"


def _entries() -> list[Method]:
    entries = [
        Method("sac", "flat SAC on actions", "SAC", agent="flat", skill_mode=""),
        Method("sac-novelty", "flat SAC with the ICM's state-action novelty of each transition as an intrinsic "
               "reward", "SAC+Novelty", agent="flat", skill_mode="", intrinsic_novelty=True),
        Method("bc-sac", "flat SAC from a behaviour-cloned policy, with a KL penalty to it", "BC+SAC", agent="flat",
               skill_mode="", offline="bc"),
        Method("iql-sac", "flat SAC from an IQL policy learnt on the demonstrations, with a KL penalty to it",
               "IQL+SAC", agent="flat", skill_mode="", offline="iql"),
        Method("spirl", "SPiRL: skills of fixed length H = 10", "SPiRL", skill_mode="spirl", termination="horizon"),
        Method("nbdi", "NBDI: decision points at the percentile of chi(s, a), variable-length skills that end "
               "where their termination head fires", "NBDI"),
        Method("nbdi-state", "NBDI with decision points from the state novelty chi(s) alone", "NBDI (state novelty)",
               measure="state"),
        Method("nbdi-action", "NBDI with decision points from the conditional action novelty chi(a|s) = "
               "chi(s, a) / chi(s)", "NBDI (conditional action novelty)", measure="conditional_action"),
        Method("nbdi-cumsum", "NBDI whose skills end once their cumulative novelty reaches the threshold",
               "NBDI-CumulativeSum", segmentation="cumsum"),
        Method("nbdi-notermdistr", "skills learnt without termination (SPiRL's model at NBDI's H): a skill ends "
               "when the novelty module scores the transition just taken at or above the threshold, else at H",
               "NBDI-NoTermDistr", skill_mode="spirl", skill_length=MAX_SKILL_LENGTH, termination="novelty"),
        Method("nbdi-fixed", "NBDI's skill model (the same fit as nbdi) with its termination head ignored: every "
               "skill runs H steps, so NBDI minus this is the effect of ending skills at decision points",
               "NBDI (head ignored, fixed H)", termination="horizon"),
        Method("relative-novelty", "decision points where Simsek & Barto's relative novelty of chi(s) along a "
               "demonstration reaches the percentile", "Relative novelty", measure="relative_state"),
    ]
    entries += [Method(f"nbdi-p{p}", f"NBDI with decision points at the {p}th percentile", f"NBDI ({p}th pct.)",
                       percentile=float(p))
                for p in (90, 95, 97, 99)]
    entries += [Method(f"spirl-fixed-{k}", f"SPiRL with skills of fixed length {k}", f"SPiRL (fixed {k})",
                       skill_mode="spirl",
                       skill_length=k, termination="horizon") for k in (20, 22, 25, 26, 30)]
    return entries


METHODS: dict[str, Method] = {m.name: m for m in _entries()}


def get_method(name: str) -> Method:
    """The registry entry ``name``; a clear error listing the known ones otherwise."""
    if name not in METHODS:
        raise ValueError(f"unknown method '{name}'; known: {', '.join(METHODS)}")
    return METHODS[name]
