"""What the closed-loop replay scripts (``kitchen_closed_loop.py``, ``stacking_closed_loop.py``)
share: the command line (a skill run folder, how many held-out episodes) and the skill model, its
dataset and the held-out episodes (those the model did not train on)."""

from __future__ import annotations

import argparse
from typing import Any

import torch


def load_held_out(description: str, data: str) -> tuple[str, Any, Any, list[int]]:
    """Parse ``SKILLS [--episodes N]`` and return ``(folder, skills, dataset, held-out episodes)``:
    a :class:`nbdi.skills.train.LoadedSkills` (model in eval mode) and its dataset. ``data`` names
    the data the skills must be fit on, for the help text."""
    from nbdi.data import load_dataset
    from nbdi.skills.train import LoadedSkills

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("skills", help=f"a skill run folder fit on {data} data")
    ap.add_argument("--episodes", type=int, default=16, help="held-out episodes to replay (default 16)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sk = LoadedSkills.load(args.skills)
    sk.model.eval()
    ds = load_dataset(sk.meta["data"])
    held_out = sorted(set(range(ds.num_episodes)) - set(sk.meta["train_episodes"]))[: args.episodes]
    return args.skills, sk, ds, held_out
