"""One seed for every generator: Python's ``random``, NumPy, torch, and the environments."""

from __future__ import annotations

import os
import random

import numpy as np


def seed_everything(seed: int, *, deterministic_torch: bool = True) -> np.random.Generator:
    """Seed Python, NumPy and torch (if installed); return a NumPy ``Generator`` for the caller.

    Environments are seeded by passing ``seed`` (or seeds derived from it with
    :func:`derive_seed`) to ``env.reset(seed=...)``.
    """
    random.seed(seed)
    np.random.seed(seed % (2**32))
    os.environ["PYTHONHASHSEED"] = str(seed)
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a core dependency
        pass
    else:
        torch.manual_seed(seed)
        if deterministic_torch:
            torch.use_deterministic_algorithms(True, warn_only=True)
    return np.random.default_rng(seed)


def derive_seed(seed: int, *names: str | int) -> int:
    """A stable seed for a sub-component (e.g. ``derive_seed(seed, "env", i)``)."""
    ss = np.random.SeedSequence([seed & 0xFFFFFFFF] + [_stable(n) for n in names])
    return int(ss.generate_state(1)[0])


def _stable(name: str | int) -> int:
    if isinstance(name, int):
        return name & 0xFFFFFFFF
    h = 2166136261
    for ch in name.encode():
        h = ((h ^ ch) * 16777619) & 0xFFFFFFFF
    return h
