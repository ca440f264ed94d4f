"""TensorBoard scalars of a run (``RUN/tb``), written through ``torch.utils.tensorboard``
(``tensorboard --logdir RUN/tb`` shows them) and read back with tensorboard's own event-file
loader (tests, quick looks)."""

from __future__ import annotations

import math
import os
from pathlib import Path

from tensorboard.backend.event_processing.event_file_loader import LegacyEventFileLoader
from torch.utils.tensorboard import SummaryWriter


class ScalarWriter:
    """``add_scalars(step, {tag: value})``: each number one scalar point (NaN and what is not a
    number are left out: nothing to draw); one event file per writer, flushed at every call."""

    def __init__(self, logdir: str | os.PathLike):
        Path(logdir).mkdir(parents=True, exist_ok=True)
        self._writer = SummaryWriter(str(logdir))

    def add_scalars(self, step: int, values: dict[str, float]) -> None:
        for tag, v in values.items():
            try:
                v = float(v)
            except (TypeError, ValueError):
                continue
            if not math.isnan(v):
                self._writer.add_scalar(tag, v, int(step))
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


def read_scalars(path: str | os.PathLike) -> list[tuple[int, str, float]]:
    """``(step, tag, value)`` of every scalar in an event file, in the file's order."""
    return [(int(event.step), value.tag, float(value.simple_value))
            for event in LegacyEventFileLoader(str(path)).Load()
            for value in event.summary.value if value.HasField("simple_value")]
