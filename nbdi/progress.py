"""Progress bars (tqdm), written to stderr so that ``--json`` output on stdout stays clean."""

from __future__ import annotations

import sys
from typing import Any, Iterable, Optional

from tqdm.auto import tqdm


def progress_bar(iterable: Optional[Iterable] = None, *, desc: str = "", total: Optional[int] = None, unit: str = "it",
                 disable: bool = False, **kwargs: Any) -> tqdm:
    return tqdm(iterable, desc=desc, total=total, unit=unit, disable=disable,
                file=sys.stderr, dynamic_ncols=True, leave=False, mininterval=1.0, **kwargs)


def close_all() -> None:
    """Close every bar still open (an error leaves its command's bars mid-line): what is printed
    next starts on a line of its own."""
    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()
