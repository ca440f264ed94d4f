"""Large allocations served from the heap and kept there once freed (glibc's malloc).

A training step allocates tensors of tens of megabytes and frees them again: a skill fit's batch
of ~3,000 stacked maze views is 80 MB as float32, and the conv stacks' gradients are of that
order. glibc serves any allocation above its mmap threshold (at most 32 MB by default) with a
fresh ``mmap`` and returns it with ``munmap`` when freed, so every step faults in those pages
anew, and freed memory at the top of the heap is trimmed back to the system. Measured on this
2-core machine: filling an 80 MB float tensor from uint8 views took 87 ms with fresh pages and
29 ms with reused ones, and the real `nbdi skills fit` loop on maze views ran 1.3x faster
(docs/skills.md, "Fast image fits"). :func:`reuse_large_allocations` raises both thresholds, so freed
blocks stay in the process for the next step; the price is that the process keeps its peak heap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
LARGEST = 1 << 30  # allocations up to 1 GiB from the heap; freed memory kept up to 2 GiB - 1


@functools.lru_cache(maxsize=1)
def _libc():
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return libc if libc is not None and hasattr(libc, "mallopt") else None


def reuse_large_allocations() -> bool:
    """Serve allocations up to 1 GiB from the heap and keep freed memory there (this process, from
    now on). Returns whether it applied: False where the C library is not glibc."""
    libc = _libc()
    if libc is None:
        return False
    ok = libc.mallopt(M_MMAP_THRESHOLD, ctypes.c_int(LARGEST))
    ok &= libc.mallopt(M_TRIM_THRESHOLD, ctypes.c_int(2 * LARGEST - 1))
    return bool(ok)
