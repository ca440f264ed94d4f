"""The one place that picks how a SAC update is computed (``sac.update`` in the config).

* ``reference``: :meth:`nbdi.rl.sac.SAC.update`, autograd; any observations; always float32;
* ``analytic``: :class:`nbdi.rl.sac_analytic.AnalyticUpdate`, hand-derived gradients, eager;
  vector observations;
* ``compiled``: :class:`nbdi.rl.sac_analytic.CompiledUpdate`, the analytic update as one
  ``torch.compile``'d graph; vector observations and a C++ compiler;
* ``auto`` (the default): the fastest of these that was measured to learn as the reference does
  (docs/rl.md): on vector observations the compiled update where a C++ compiler is installed,
  else the analytic one; on image observations the reference.

All of them compute the reference's numbers (float32; tested); ``precision: bf16`` lowers the
analytic updates' wide products to bfloat16.
"""

from __future__ import annotations

import os
import shutil
from typing import Callable

import torch

from ..precision import resolve_precision
from . import sac_analytic
from .sac import SAC

Update = Callable[[dict], dict]


def cpp_compiler() -> str | None:
    """The C++ compiler torch.compile would build with (``$CXX``, else ``g++``, ``c++`` or
    ``clang++`` on the PATH), or None."""
    names = [os.environ["CXX"]] if os.environ.get("CXX") else ["g++", "c++", "clang++"]
    return next((path for path in map(shutil.which, names) if path), None)


def resolve_update(sac: SAC) -> str:
    """The implementation ``sac.cfg.update`` names for this SAC (``auto`` resolved); a clear
    error for one that cannot run it."""
    name = sac.cfg.update
    vector = sac_analytic.supported(sac)
    if name == "auto":
        if not vector:
            return "reference"
        return "compiled" if cpp_compiler() else "analytic"
    if name in ("analytic", "compiled") and not vector:
        if sac.kl_to_prior and not sac.skills:
            raise ValueError(f"sac.update={name} has no KL to a prior policy (bc-sac, iql-sac); use sac.update="
                             "reference or auto")
        raise ValueError(f"sac.update={name} needs vector observations (this agent reads image views); "
                         "use sac.update=reference or auto")
    if name == "reference" and sac.cfg.precision == "bf16":
        raise ValueError("sac.update=reference runs in float32; sac.precision=bf16 applies to the analytic "
                         "and compiled updates")
    return name


def make_update(sac: SAC) -> Update:
    """``update(batch) -> metrics``: one SAC update, computed as ``sac.cfg.update`` says."""
    name = resolve_update(sac)
    if name == "reference":
        return sac.update
    dtype = torch.bfloat16 if resolve_precision(sac.cfg.precision) == "bf16" else torch.float32
    if name == "compiled":
        # chosen by auto: a toolchain that cannot build the graph falls back to the analytic update
        return sac_analytic.CompiledUpdate(sac, dtype, fall_back=sac.cfg.update == "auto")
    return sac_analytic.AnalyticUpdate(sac, dtype)
