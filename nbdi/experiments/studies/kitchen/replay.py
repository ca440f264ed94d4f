"""The kitchen's side of the closed-loop replays (:mod:`.closed_loop`, :mod:`.subtask_replay`; the
shared part is :mod:`nbdi.experiments.studies.replay`): ``--arm-gain``, and the hooks that turn
the kitchen's live observation into the model's state and a decoded action into the one to step."""

from __future__ import annotations

import argparse
from typing import Any, Callable, Optional

import numpy as np

from .. import replay

OPTIONS = {"arm_gain": 1.0}  # the command line's options for the kitchen hooks below


def load_held_out(description: str, data: str, argv: Optional[list[str]] = None
                  ) -> tuple[str, Any, Any, list[int]]:
    """The replays' command line (:func:`nbdi.experiments.studies.replay.load_held_out`) with the
    kitchen's ``--arm-gain``, which the hooks below read."""
    def arm_gain(ap: argparse.ArgumentParser) -> None:
        ap.add_argument("--arm-gain", type=float, default=1.0,
                        help="multiply the decoded arm actions by this before stepping (default 1: as decoded)")

    folder, sk, ds, held_out, args = replay.load_held_out(description, data, argv, arm_gain)
    OPTIONS["arm_gain"] = args.arm_gain
    return folder, sk, ds, held_out


def kitchen_live_state(sk: Any, env: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The skill model's state from the kitchen's live 30-d observation: the observation itself,
    or for a model fit on the 60-d state of ``tool_features`` the observation with its
    task-space features (forward kinematics on the env's model)."""
    dim = int(sk.meta["state_dim"])
    if dim == 30:
        return lambda obs: np.asarray(obs, np.float32)
    from .tool_features import STATE_DIM, ToolFeatures

    if dim != STATE_DIM:
        raise ValueError(f"kitchen skills: expected a 30-d or {STATE_DIM}-d state, the model has {dim}")
    return ToolFeatures(env.sim[0]).state


def kitchen_live_action(ds: Any, env: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The action to step the kitchen with for a decoded one: the decoded action, or for skills fit
    on the actions of ``hold_actions`` (the arm's holding term taken out) the decoded
    action plus the live holding term; the arm's part times ``--arm-gain``. Clipped to the action
    range."""
    from .hold_actions import MARK, live_hold

    gain = np.ones(9, np.float32)
    gain[:7] = OPTIONS["arm_gain"]
    if ds.attrs.get("actions") != MARK:
        return lambda a: np.clip(a * gain, -1.0, 1.0)
    hold = live_hold(env)
    return lambda a: np.clip(a * gain + hold(), -1.0, 1.0)
