"""What the closed-loop replays share (the kitchen's :mod:`.kitchen.closed_loop` and
:mod:`.kitchen.subtask_replay`, :mod:`.stacking_closed_loop`): their command line (a skill run
folder, how many held-out episodes), the skill model with its dataset and the episodes it did not
train on, and the posterior's skill for a demonstration's segment as tensors to decode it with."""

from __future__ import annotations

import argparse
from typing import Any, Callable, Optional

import numpy as np
import torch

from ...data import load_dataset
from ...skills.train import LoadedSkills


def load_held_out(description: str, data: str, argv: Optional[list[str]] = None,
                  options: Optional[Callable[[argparse.ArgumentParser], None]] = None
                  ) -> tuple[str, LoadedSkills, Any, list[int], argparse.Namespace]:
    """Parse ``SKILLS [--episodes N]`` (and what ``options`` adds) and return ``(folder, skills,
    dataset, held-out episodes, arguments)``; ``data`` names the data the skills must be fit on, for
    the help text."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("skills", help=f"a skill run folder fit on {data} data")
    ap.add_argument("--episodes", type=int, default=16, help="held-out episodes to replay (default 16)")
    if options is not None:
        options(ap)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    sk = LoadedSkills.load(args.skills)
    ds = load_dataset(sk.meta["data"])
    return args.skills, sk, ds, sk.held_out_episodes(ds.num_episodes)[: args.episodes], args


def encode(sk: LoadedSkills, states: np.ndarray, views: Optional[np.ndarray], actions: np.ndarray
           ) -> tuple[torch.Tensor, torch.Tensor, Optional[torch.Tensor]]:
    """The posterior's mean skill ``(1, nz)`` for one segment of a demonstration
    (:meth:`nbdi.skills.train.LoadedSkills.posterior_skill`), with the normalised states and the
    views as tensors for decoding the same segment."""
    z = torch.from_numpy(sk.posterior_skill(states, actions, views))[None]
    s = torch.from_numpy(sk.normaliser(states.astype(np.float32)))
    v = torch.from_numpy(views) if views is not None else None
    return z, s, v
