"""Run folders: every command that produces results writes one.

    RUN/
      config.yaml     the resolved config (defaults + YAML + command-line overrides)
      metrics.csv     one row per logged step; appended as the run goes
      log.txt         the run's log
      checkpoints/    resumable state (later stages)
      plots/          figures

Opening an existing run folder with ``resume=True`` keeps its metrics and log; opening it
without refuses to overwrite unless the folder is empty, so results are never lost by accident.
A run folder has one writer at a time: :class:`Run` holds ``RUN/.lock`` (an OS file lock, freed
when its process ends however it ends), and a second process that opens the folder, to resume or
overwrite it, is refused with the first one's process id.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Optional

from filelock import FileLock, Timeout

from .config import dump_config
from .io import write_text_atomic


class RunFolderError(ValueError):
    pass


LOCK_FILE = ".lock"
# the folders this process holds, resolved path -> [FileLock, holders]: a process may open its
# own folder twice (a resumed fit reopening its run); only other processes are refused
_HELD: dict[Path, list] = {}


class FolderLock:
    """An exclusive OS lock (``filelock``: ``flock`` on Unix) on ``folder/name``, held until
    :meth:`release` or the end of the process. The file records the holder's pid and command,
    which the refusal quotes (a refused attempt leaves the record as it was)."""

    def __init__(self, folder: str | os.PathLike, name: str = LOCK_FILE, what: str = "run folder"):
        self.key = (Path(folder) / name).resolve()
        self.released = False
        if self.key in _HELD:
            _HELD[self.key][1] += 1
            return
        self.key.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(self.key)
        try:
            lock.acquire(timeout=0)
        except Timeout:
            try:
                holder = self.key.read_text().strip()
            except OSError:
                holder = ""
            raise RunFolderError(
                f"{Path(folder)}: this {what} is in use by {holder or 'another process'}; two writers would mix "
                "their results: wait for it to finish, or stop it first (a stopped run resumes)") from None
        with open(self.key, "w") as f:
            f.write(f"pid {os.getpid()} (`{' '.join(sys.argv[1:])}`, since {time.strftime('%Y-%m-%d %H:%M:%S')})\n")
        _HELD[self.key] = [lock, 1]

    def release(self) -> None:
        if self.released:
            return
        self.released = True
        held = _HELD.get(self.key)
        if held is None:
            return
        held[1] -= 1
        if held[1] == 0:
            del _HELD[self.key]
            held[0].release()  # the file stays, harmless


# what a run folder holds, which --overwrite replaces
RUN_SUBFOLDERS = ("checkpoints", "plots", "tb")
RUN_FILES = ("metrics.csv", "log.txt", "config.yaml", "summary.json")


class Run:
    def __init__(self, path: str | os.PathLike, config: Any = None, *, resume: bool = False,
                 overwrite: bool = False, name: str = "nbdi"):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"{self.path}: exists and is not a folder")
        existing = self.path.is_dir() and any(p.name != LOCK_FILE for p in self.path.iterdir())
        # taken before anything is read or removed: a second writer must not resume from, or
        # --overwrite, a folder whose run is still going
        self._lock: Optional[FolderLock] = FolderLock(self.path)
        if existing and not (resume or overwrite):
            self._lock.release()
            raise RunFolderError(
                f"{self.path}: run folder exists and is not empty; pass --resume to continue it "
                f"or --overwrite to replace its results")
        if overwrite and not resume:
            # the previous run's results go, checkpoints included: a stale last.pt would be resumed
            # as this run's after an interrupt, a stale policy.pt read as its result. Files a run
            # folder does not make (a user's notes) stay.
            for sub in RUN_SUBFOLDERS:
                shutil.rmtree(self.path / sub, ignore_errors=True)
            for f in RUN_FILES:
                (self.path / f).unlink(missing_ok=True)
        (self.path / "checkpoints").mkdir(exist_ok=True)
        (self.path / "plots").mkdir(exist_ok=True)
        if config is not None:
            write_text_atomic(self.path / "config.yaml", dump_config(config))
        self.metrics_path = self.path / "metrics.csv"
        self._fieldnames: list[str] | None = None
        if self.metrics_path.exists() and self.metrics_path.stat().st_size > 0:
            with open(self.metrics_path, newline="") as f:
                self._fieldnames = next(csv.reader(f), None)
        self.logger = logging.getLogger(f"{name}.run.{id(self)}")
        self.logger.setLevel(logging.INFO)
        self.logger.propagate = False
        self._handler = logging.FileHandler(self.path / "log.txt")
        self._handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        self.logger.addHandler(self._handler)

    def log(self, message: str, *args: Any) -> None:
        self.logger.info(message, *args)

    def log_metrics(self, row: Mapping[str, Any]) -> None:
        """Append one row to ``metrics.csv``. The first row fixes the columns."""
        row = dict(row)
        if self._fieldnames is None:
            self._fieldnames = list(row)
            with open(self.metrics_path, "w", newline="") as f:
                csv.writer(f).writerow(self._fieldnames)
        extra = set(row) - set(self._fieldnames)
        if extra:
            raise RunFolderError(f"{self.metrics_path}: new metric column(s) {sorted(extra)} "
                                 f"after the header {self._fieldnames}")
        with open(self.metrics_path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self._fieldnames).writerow(
                {k: _fmt(row.get(k, "")) for k in self._fieldnames})

    def close(self) -> None:
        self.logger.removeHandler(self._handler)
        self._handler.close()
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v)  # full precision, so identical runs give identical files
    if hasattr(v, "item"):
        return _fmt(v.item())
    return v


def best_checkpoint(run: str | os.PathLike, what: str, command: str) -> Path:
    """``RUN/checkpoints/best.pt`` (or ``run`` itself when it is a file), or a clear error."""
    p = Path(run)
    path = p / "checkpoints" / "best.pt" if p.is_dir() else p
    if not path.exists():
        raise RunFolderError(f"{p}: no trained {what} here (expected checkpoints/best.pt; run "
                             f"`{command}` first)")
    return path


def metric_float(v: Any) -> float:
    """A metrics.csv cell as a number: empty, missing or unparsable cells are NaN."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def read_metrics(path: str | os.PathLike) -> list[dict[str, str]]:
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.csv"
    with open(p, newline="") as f:
        return list(csv.DictReader(f))
