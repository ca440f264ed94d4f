"""Checkpoints load as data, never as code.

Every checkpoint this project writes holds state dicts, tensors, numbers, strings, lists and
dicts. :func:`load_checkpoint` reads one with ``torch.load(weights_only=True)``: PyTorch's
restricted unpickler rebuilds those and nothing else, so a run folder from elsewhere whose
``.pt`` carries a pickled call (``os.system``, any importable function) is refused before the
call could run. A user who trusts such a file (one written by code that stored objects) opts in
with ``nbdi --trust-checkpoint``: it sets ``NBDI_TRUST_CHECKPOINTS=1`` for the command and for the
stages a pipeline starts, and the file is then unpickled in full.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import torch

TRUST_ENV = "NBDI_TRUST_CHECKPOINTS"


class UntrustedCheckpoint(ValueError):
    """A checkpoint that holds more than data (bad input: the command exits 2 with one line)."""


def trusted() -> bool:
    """Whether this process loads checkpoints in full (``nbdi --trust-checkpoint``)."""
    return os.environ.get(TRUST_ENV) == "1"


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The checkpoint at ``path``, on the CPU, loaded as data (see the module); an
    :class:`UntrustedCheckpoint` naming the file and what it holds when it needs more."""
    try:
        return torch.load(path, map_location="cpu", weights_only=not trusted())
    except pickle.UnpicklingError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        what = next((ln for ln in lines if ln.startswith("Unsupported")), lines[-1] if lines else "")
        raise UntrustedCheckpoint(
            f"{Path(path)}: not loaded: the checkpoint holds more than weights and data ({what}), and "
            f"unpickling it could run code from it; if you trust where it came from, rerun with "
            f"`nbdi --trust-checkpoint ...` (loads it in full, with whatever code it carries)") from None
