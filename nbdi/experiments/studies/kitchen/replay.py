"""What the closed-loop replays (:mod:`.closed_loop`, :mod:`.subtask_replay`, the stacking study's
``stacking_closed_loop``) share: the command line (a skill run folder, how many held-out episodes), the skill model, its
dataset and the held-out episodes (those the model did not train on), and the posterior's skill
for a demonstration's segment."""

from __future__ import annotations

import argparse
from typing import Any, Callable, Optional

import numpy as np
import torch

OPTIONS = {"arm_gain": 1.0}  # the command line's options for the kitchen hooks below


def load_held_out(description: str, data: str, argv: Optional[list[str]] = None
                  ) -> tuple[str, Any, Any, list[int]]:
    """Parse ``SKILLS [--episodes N]`` and return ``(folder, skills, dataset, held-out episodes)``:
    a :class:`nbdi.skills.train.LoadedSkills` (model in eval mode) and its dataset. ``data`` names
    the data the skills must be fit on, for the help text."""
    from ....data import load_dataset
    from ....skills.train import LoadedSkills

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("skills", help=f"a skill run folder fit on {data} data")
    ap.add_argument("--episodes", type=int, default=16, help="held-out episodes to replay (default 16)")
    if data == "kitchen":
        ap.add_argument("--arm-gain", type=float, default=1.0,
                        help="multiply the decoded arm actions by this before stepping (default 1: as decoded)")
    args = ap.parse_args(argv)
    OPTIONS["arm_gain"] = getattr(args, "arm_gain", 1.0)
    torch.set_num_threads(1)
    sk = LoadedSkills.load(args.skills)
    sk.model.eval()
    ds = load_dataset(sk.meta["data"])
    held_out = sk.held_out_episodes(ds.num_episodes)[: args.episodes]
    return args.skills, sk, ds, held_out


def encode(sk: Any, states: np.ndarray, views: Optional[np.ndarray], actions: np.ndarray
           ) -> tuple[torch.Tensor, torch.Tensor, Optional[torch.Tensor]]:
    """The posterior's mean skill ``(1, nz)`` for one segment of a demonstration
    (:meth:`nbdi.skills.train.LoadedSkills.posterior_skill`), with the normalised states and the
    views as tensors for decoding the same segment."""
    z = torch.from_numpy(sk.posterior_skill(states, actions, views))[None]
    s = torch.from_numpy(sk.normaliser(states.astype(np.float32)))
    v = torch.from_numpy(views) if views is not None else None
    return z, s, v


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
