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
import re
from pathlib import Path

import torch

TRUST_ENV = "NBDI_TRUST_CHECKPOINTS"


class UntrustedCheckpoint(ValueError):
    """A checkpoint that holds more than data (bad input: the command exits 2 with one line)."""


class UnreadableCheckpoint(ValueError):
    """A checkpoint that is not one: corrupt, truncated, or not a torch file (exit 2, one line)."""


def trusted() -> bool:
    """Whether this process loads checkpoints in full (``nbdi --trust-checkpoint``)."""
    return os.environ.get(TRUST_ENV) == "1"


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The checkpoint at ``path``, on the CPU, loaded as data (see the module). An
    :class:`UntrustedCheckpoint` naming the file and the object it would have to build when it
    needs more; an :class:`UnreadableCheckpoint` when it is no checkpoint at all."""
    try:
        return torch.load(path, map_location="cpu", weights_only=not trusted())
    except (pickle.UnpicklingError, EOFError, RuntimeError) as exc:
        text = str(exc)
        refused = re.search(r"GLOBAL (\S+)", text)
        if refused and not trusted():
            raise UntrustedCheckpoint(
                f"{Path(path)}: not loaded: the checkpoint holds more than weights and data (it would build "
                f"{refused.group(1)}), and unpickling it could run code from it; if you trust where it came "
                f"from, rerun with `nbdi --trust-checkpoint ...` (loads it in full, with whatever code it "
                f"carries)") from None
        if isinstance(exc, RuntimeError) and "PytorchStreamReader" not in text:
            raise  # not the file's fault
        raise UnreadableCheckpoint(f"{Path(path)}: not a readable checkpoint (corrupt, truncated, or not written by "
                                   f"torch.save)") from None
