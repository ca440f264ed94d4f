"""What a running stage is doing, in one line, and a block of such lines kept live on a terminal.

A stage's line comes from its own files, so that it can be read wherever the stage runs: the last
progress bar it drew in its log (tqdm writes ``\\r``-separated updates) and, for a run folder
with a ``metrics.csv``, the latest evaluation (``eval_success``, else ``eval_score``, else
``eval_return``).
"""

from __future__ import annotations

import csv
import io
import math
import sys
import time
from pathlib import Path
from typing import Optional, TextIO

TAIL_BYTES = 4096
EVAL_KEYS = ("eval_success", "eval_score", "eval_return")


def last_progress(log: Path) -> str:
    """The log's last non-empty line or progress-bar update, stripped ('' for no log yet)."""
    try:
        with open(log, "rb") as f:
            f.seek(0, io.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - TAIL_BYTES))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return ""
    for piece in reversed(tail.replace("\r", "\n").split("\n")):
        if piece.strip():
            return piece.strip()
    return ""


def last_evaluation(run: Optional[Path]) -> str:
    """``"eval_success 0.75 at 40000"`` from the run folder's latest evaluated metrics row ('' if none)."""
    if run is None:
        return ""
    path = run / "metrics.csv"
    try:
        text = path.read_text()
    except OSError:
        return ""
    rows = list(csv.DictReader(io.StringIO(text)))
    for row in reversed(rows):
        for key in EVAL_KEYS:
            try:
                value = float(row.get(key) or "nan")
            except ValueError:
                continue
            if math.isfinite(value):
                return f"{key} {value:.3g} at {row.get('env_steps', '?')}"
    return ""


def stage_line(log: Path, run: Optional[Path]) -> str:
    """One line: the stage's progress bar, then its latest evaluation where it has one."""
    parts = [p for p in (last_progress(log), last_evaluation(run)) if p]
    return " | ".join(parts) if parts else "starting"


class LiveLines:
    """One line per running stage on ``stream``: redrawn in place on a terminal, else printed
    when they change and at most every ``plain_every_s`` seconds (a log file gets a trace, not a
    flood)."""

    def __init__(self, stream: TextIO = sys.stderr, plain_every_s: float = 60.0, width: int = 160):
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.plain_every_s = plain_every_s
        self.width = width
        self._drawn = 0
        self._last_plain = 0.0
        self._last_lines: dict[str, str] = {}

    def update(self, lines: dict[str, str]) -> None:
        text = [f"  {name}: {line}"[: self.width] for name, line in sorted(lines.items())]
        if self.tty:
            self.clear()
            if text:
                self.stream.write("\n".join(text) + "\n")
            self._drawn = len(text)
            self.stream.flush()
            return
        now = time.time()
        if lines != self._last_lines and now - self._last_plain >= self.plain_every_s:
            self.stream.write("".join(t + "\n" for t in text))
            self.stream.flush()
            self._last_plain, self._last_lines = now, dict(lines)

    def clear(self) -> None:
        """Erase the drawn block (a terminal only), so that a message can be printed above it."""
        if self.tty and self._drawn:
            self.stream.write("\x1b[1A\x1b[2K" * self._drawn)
            self.stream.flush()
        self._drawn = 0
