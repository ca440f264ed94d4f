"""D4RL-style flat HDF5: root datasets ``observations (N, d)``, ``actions (N, a)``, ``rewards``,
``terminals``, ``timeouts`` (and optionally ``next_observations``, ``infos/*``).

Episodes are split after every step whose ``terminals`` or ``timeouts`` flag is set. Steps after
the last flag form a final episode marked ``{"ends_at_file_end": true}`` in its metadata, rather
than being dropped. ``timeouts`` becomes ``truncations``; other per-step arrays keep their names
(``infos/qpos`` becomes ``infos.qpos``). Arrays whose first dimension is not ``N`` (D4RL's
``metadata/*``: policy weights and such) are listed in ``attrs["skipped_keys"]``.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ..errors import DatasetError
from ..native import open_hdf5
from .registry import EpisodeSource, Format, register_format

_RENAME = {"timeouts": "truncations"}


def detect(path: str) -> bool:
    p = Path(path)
    if not (p.is_file() and p.suffix in (".h5", ".hdf5")):
        return False
    try:
        with open_hdf5(p) as f:
            return "observations" in f and "actions" in f and isinstance(f["observations"], h5py.Dataset)
    except DatasetError:
        return False


def diagnose(path: str) -> str | None:
    """A flat HDF5 file with D4RL's ``observations`` but without another key it needs."""
    p = Path(path)
    if not (p.is_file() and p.suffix in (".h5", ".hdf5")):
        return None
    try:
        with open_hdf5(p) as f:
            if "observations" not in f or not isinstance(f["observations"], h5py.Dataset):
                return None
            missing = [k for k in ("actions",) if k not in f]
            return f"key '{missing[0]}' is missing (found {sorted(f.keys())})" if missing else None
    except DatasetError:
        return None


def episode_bounds(terminals: np.ndarray, timeouts: np.ndarray) -> list[tuple[int, int, bool]]:
    """``(start, stop, ends_at_file_end)`` for each episode of a flat D4RL buffer."""
    n = len(terminals)
    ends = np.flatnonzero(np.logical_or(terminals, timeouts)) + 1
    bounds, start = [], 0
    for stop in ends.tolist():
        bounds.append((start, stop, False))
        start = stop
    if start < n:
        bounds.append((start, n, True))
    return bounds


def read(path: str) -> EpisodeSource:
    f = open_hdf5(path)
    try:
        for k in ("observations", "actions"):
            if k not in f:
                raise DatasetError(f"missing (found {sorted(f.keys())})", path=path, key=k)
        n = f["observations"].shape[0]
        if "terminals" not in f and "timeouts" not in f:
            raise DatasetError("missing: 'terminals' and/or 'timeouts' are needed to split episodes",
                               path=path, key="terminals")
        per_step, skipped = {}, []

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                if obj.ndim >= 1 and obj.shape[0] == n:
                    per_step[_RENAME.get(name, name).replace("/", ".")] = obj
                else:
                    skipped.append(name)

        f.visititems(visit)
        for k in ("actions", "rewards", "terminals", "timeouts"):
            if k in f and f[k].shape[0] != n:
                raise DatasetError(f"{f[k].shape[0]} rows, expected {n} (the length of 'observations')",
                                   path=path, key=k)
        zeros = np.zeros(n, dtype=bool)
        try:
            term = np.asarray(f["terminals"][...]).astype(bool) if "terminals" in f else zeros
            tout = np.asarray(f["timeouts"][...]).astype(bool) if "timeouts" in f else zeros
        except OSError as exc:
            raise DatasetError(f"cannot read episode flags (truncated or corrupt?) [{exc}]", path=path) from None
        bounds = episode_bounds(term, tout)
    except BaseException:
        f.close()
        raise

    def episodes():
        try:
            for start, stop, open_end in bounds:
                ep = {}
                for k, d in per_step.items():
                    try:
                        a = np.asarray(d[start:stop])
                    except OSError as exc:
                        raise DatasetError(f"cannot read rows {start}:{stop} (truncated or corrupt?) [{exc}]",
                                           path=path, key=k) from None
                    ep[k] = a.astype(bool) if k in ("terminals", "truncations") else a
                meta = {"rows": [start, stop]}
                if open_end:
                    meta["ends_at_file_end"] = True
                yield ep, meta, {}
        finally:
            f.close()

    return EpisodeSource(attrs={"format": "d4rl", "skipped_keys": skipped}, num_episodes=len(bounds),
                         episodes=episodes())


register_format(Format("d4rl", "D4RL-style flat HDF5 (observations, actions, terminals, timeouts)",
                       detect, read, diagnose=diagnose))
