"""SIGINT and SIGTERM as one exception, seen even where a library swallows it.

``install()`` (the command line does it) makes both signals raise :class:`Interrupted`, a
``KeyboardInterrupt``, so that every ``atomic_path`` and writer removes its temporary file and
nothing partial is published. An interrupt raised inside a callback that a library catches
(h5py's weakref callbacks print it and go on) is recorded too: long loops call
:func:`raise_if_interrupted`, and the command line reports an interrupted command even when the
command returned.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType
from typing import Callable

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
_received: list[int] = []


class Interrupted(KeyboardInterrupt):
    """The process received SIGINT or SIGTERM."""


def _handler(signum: int, frame: FrameType | None) -> None:
    if _received:  # a second signal (Ctrl-C again, or the pipeline passing it on) must not cut the cleanup short
        return
    _received.append(signum)
    raise Interrupted(signal.Signals(signum).name)


def _quiet_unraisable(previous: Callable) -> Callable:
    """An interrupt raised inside a callback that Python cannot propagate (a weakref callback)
    is recorded already and raised again at the next check: print nothing for it."""
    def hook(unraisable: object) -> None:
        if not isinstance(getattr(unraisable, "exc_value", None), KeyboardInterrupt):
            previous(unraisable)

    hook.nbdi_interrupts = True
    return hook


def install() -> None:
    """Raise :class:`Interrupted` on SIGINT and SIGTERM in this process (main thread only)."""
    _received.clear()
    if not getattr(sys.unraisablehook, "nbdi_interrupts", False):
        sys.unraisablehook = _quiet_unraisable(sys.unraisablehook)
    for sig in EXIT_CODES:
        try:
            signal.signal(sig, _handler)
        except ValueError:  # not the main thread: signals stay as they are
            return


def received() -> int | None:
    """The first signal received since :func:`install`, or None."""
    return _received[0] if _received else None


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` if a signal arrived (also one whose exception was swallowed)."""
    if _received:
        raise Interrupted(signal.Signals(_received[0]).name)


def exit_after_interrupt(code: int) -> None:
    """End an interrupted process now, without the interpreter's teardown.

    By the time this runs the interrupt has unwound the command (every ``atomic_path`` removed its
    temporary file, every ``with`` closed its file). What remains is freeing the physics models,
    torch and the replay buffer, which takes most of a second with 8 kitchen environments: skipping
    it keeps the stop within a second. Worker processes this one started are stopped first.
    """
    import multiprocessing

    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(timeout=0.5)
    # a terminated worker pool's semaphores are released when it is collected; without this the
    # resource tracker warns about them after the process is gone
    import gc

    gc.collect()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
