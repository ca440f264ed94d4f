"""Mixed precision on the CPU: bfloat16 autocast where the processor computes it natively.

On CPUs with AMX or AVX512-BF16 (Intel Sapphire Rapids and later, AMD Zen 4 and later) oneDNN runs
bf16 matrix products and LSTMs several times faster than float32; elsewhere bf16 is emulated and
slower, so ``"auto"`` only picks it where the hardware has it. Weights, optimiser state and losses
stay float32 either way (autocast only lowers the networks' forward products).

``flush_denormals`` sets the CPU's flush-to-zero / denormals-are-zero modes: see its docstring.
"""

from __future__ import annotations

import functools
from pathlib import Path

from .config import require_choice

PRECISIONS = ("auto", "fp32", "bf16")


@functools.lru_cache(maxsize=1)
def cpu_has_native_bf16() -> bool:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return bool(flags & {"amx_bf16", "avx512_bf16"})
    return False


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bf16"`` on CPUs with native bf16, else ``"fp32"``; others pass through."""
    require_choice(precision, "precision", PRECISIONS)
    if precision == "auto":
        return "bf16" if cpu_has_native_bf16() else "fp32"
    return precision


def flush_denormals(on: bool = True) -> bool:
    """Treat float32 values below 1.2e-38 (denormals) as zero, in this process's compute threads.

    Why: Adam's first moment of a weight that stops getting gradient (a dead ReLU unit) decays by
    0.9 per step and, after ~850 steps, is a denormal; x86 cores take ~100 cycles for each
    operation on one, and SAC's critics hold tens of thousands of such moments (docs/rl.md
    gives the effect on the update). The values flushed are 1e-30 of anything they are added to, so the learning is
    unchanged (deep-learning frameworks commonly run so). Returns whether the CPU supports it.

    ``torch.set_flush_denormal`` sets the calling thread's MXCSR; threads started later inherit
    it, and torch's intra-op workers follow it (tested: ``tests/test_rl.py``)."""
    import torch

    return bool(torch.set_flush_denormal(on))


@functools.lru_cache(maxsize=1)
def bf16_lstm_runs() -> bool:
    """Whether this CPU's oneDNN runs an LSTM under bfloat16 autocast (the skill model's encoder).

    On CPUs without AVX-512 (AVX2 only) oneDNN cannot create the bf16 LSTM primitive at all
    ("could not create a primitive descriptor"), so ``precision: bf16`` cannot fit a skill model
    there; checked once, on a 1-step LSTM."""
    import torch

    try:
        lstm = torch.nn.LSTM(4, 4, batch_first=True)
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            lstm(torch.zeros(1, 2, 4))
    except RuntimeError:
        return False
    return True
