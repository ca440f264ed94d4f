"""Checks run on every dataset nbdi reads or writes. Nothing is dropped or truncated silently:
any problem raises ``DatasetError`` naming the file, the key (and episode/step) and what was
expected and found."""

from __future__ import annotations

import os
from typing import Mapping

import numpy as np

from .dataset import REQUIRED_KEYS, TrajectoryDataset
from .errors import DatasetError

_CHUNK_ROWS = 1 << 16  # rows per finiteness check on lazy data


def _is_float(dtype) -> bool:
    return np.issubdtype(dtype, np.floating)


def float32_conversions(ds: TrajectoryDataset, keys: tuple[str, ...] = ("observations", "actions")) -> list[str]:
    """The lines a stage logs for the keys it reads as float32 that the file stores otherwise
    (float16, float64): ``"observations: float64, read as float32"``. Integer actions (discrete
    indices) and uint8 views are read as they are."""
    notes = []
    for key in keys:
        if key in ds and _is_float(ds[key].dtype) and np.dtype(ds[key].dtype) != np.float32:
            notes.append(f"{key}: {np.dtype(ds[key].dtype).name}, read as float32")
    return notes


def validate(
    ds: TrajectoryDataset,
    *,
    min_episode_length: int = 1,
    expected_shapes: Mapping[str, tuple] | None = None,
    check_finite: bool = True,
) -> TrajectoryDataset:
    """Raise ``DatasetError`` on the first problem found; return ``ds`` unchanged otherwise."""
    src = ds.source
    for k in REQUIRED_KEYS:
        if k not in ds.fields:
            raise DatasetError(
                f"missing required key (found keys: {sorted(ds.fields)})", path=src, key=k
            )
    lengths, starts = ds.lengths, ds.starts
    if lengths.ndim != 1 or starts.shape != lengths.shape:
        raise DatasetError(
            f"episode index malformed: starts {starts.shape}, lengths {lengths.shape}", path=src
        )
    if len(lengths) == 0:
        raise DatasetError("dataset has no episodes (expected at least one)", path=src)
    for e in np.flatnonzero(lengths < max(1, min_episode_length))[:1]:
        what = "empty" if lengths[e] == 0 else "too short"
        raise DatasetError(
            f"{what}: {int(lengths[e])} steps, expected at least {max(1, min_episode_length)}",
            path=src,
            episode=int(e),
        )
    expected_starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    if not np.array_equal(starts, expected_starts):
        e = int(np.flatnonzero(starts != expected_starts)[0])
        raise DatasetError(
            f"episode start {int(starts[e])} does not follow the previous episode "
            f"(expected {int(expected_starts[e])})",
            path=src,
            episode=e,
        )
    total = int(lengths.sum())
    for k, arr in ds.fields.items():
        if arr.shape[0] != total:
            raise DatasetError(
                f"{arr.shape[0]} rows, but the episodes add up to {total} steps "
                f"(mismatched lengths)",
                path=src,
                key=k,
            )
    _check_dtypes(ds)
    _check_nonempty(ds)
    if expected_shapes:
        for k, shape in expected_shapes.items():
            found = ds.step_shape(k)
            if tuple(shape) != found:
                raise DatasetError(
                    f"per-step shape expected {tuple(shape)}, found {found}", path=src, key=k
                )
    if len(ds.metadata) != len(lengths):
        raise DatasetError(
            f"{len(ds.metadata)} metadata entries for {len(lengths)} episodes", path=src
        )
    for k, arr in ds.final.items():
        if arr.shape[0] != len(lengths):
            raise DatasetError(
                f"{arr.shape[0]} final observations for {len(lengths)} episodes",
                path=src,
                key=f"final/{k}",
            )
    if check_finite:
        for k, arr in ds.fields.items():
            if _is_float(arr.dtype):
                _check_finite(ds, k, arr)
    return ds


def _check_dtypes(ds: TrajectoryDataset) -> None:
    src, f = ds.source, ds.fields
    if not _is_float(f["observations"].dtype):
        raise DatasetError(
            f"dtype expected floating point, found {f['observations'].dtype}",
            path=src,
            key="observations",
        )
    adt = f["actions"].dtype
    if not (_is_float(adt) or np.issubdtype(adt, np.integer)):
        raise DatasetError(
            f"dtype expected float (continuous) or integer (discrete), found {adt}",
            path=src,
            key="actions",
        )
    if np.issubdtype(adt, np.integer):  # discrete: one index per step, 0 .. n - 1
        step = tuple(f["actions"].shape[1:])
        if step not in ((), (1,)):
            raise DatasetError(
                f"integer actions are discrete indices: expected one per step (shape (N,) or (N, 1)), "
                f"found per-step shape {step} (continuous actions must be floating point)",
                path=src,
                key="actions",
            )
        low = int(np.min(f["actions"][...])) if f["actions"].shape[0] else 0
        if low < 0:
            raise DatasetError(
                f"integer actions are discrete indices 0, 1, ...: found {low}", path=src, key="actions"
            )
    if "images" in f:
        img = f["images"]
        if img.dtype != np.uint8 or img.ndim != 4:
            raise DatasetError(
                f"expected uint8 (N, H, W, C), found {img.dtype} of shape {tuple(img.shape)}",
                path=src,
                key="images",
            )
    if "rewards" in f:
        r = f["rewards"]
        if r.ndim != 1 or not (_is_float(r.dtype) or np.issubdtype(r.dtype, np.integer)):
            raise DatasetError(
                f"expected a numeric (N,) array, found {r.dtype} of shape {tuple(r.shape)}",
                path=src,
                key="rewards",
            )
    for k in ("terminals", "truncations"):
        if k in f:
            a = f[k]
            if a.ndim != 1 or not (a.dtype == np.bool_ or np.issubdtype(a.dtype, np.integer)):
                raise DatasetError(
                    f"expected a bool (N,) array, found {a.dtype} of shape {tuple(a.shape)}",
                    path=src,
                    key=k,
                )


def check_step_shape(step: tuple, *, path: str | os.PathLike | None, key: str) -> None:
    """A per-step shape with a zero-sized dimension holds no data: refused (the native writer's
    check of every key it writes, and :func:`validate`'s of every key it reads)."""
    if any(int(d) == 0 for d in step):
        raise DatasetError(f"per-step shape {tuple(int(d) for d in step)} has a zero-sized dimension: expected "
                           f"every dimension >= 1 (an empty array holds no data)", path=path, key=key)


def _check_nonempty(ds: TrajectoryDataset) -> None:
    """No per-step array (nor a final observation) has a zero-sized dimension: an observation of
    width 0 would train on nothing, and report it as data."""
    for key, arr in [*ds.fields.items(), *((f"final/{k}", a) for k, a in ds.final.items())]:
        check_step_shape(arr.shape[1:], path=ds.source, key=key)


def _check_finite(ds: TrajectoryDataset, key: str, arr) -> None:
    n = arr.shape[0]
    for lo in range(0, n, _CHUNK_ROWS):
        block = np.asarray(arr[lo : lo + _CHUNK_ROWS])
        bad = ~np.isfinite(block.reshape(len(block), -1)).all(axis=1)
        if bad.any():
            row = lo + int(np.flatnonzero(bad)[0])
            e = int(np.searchsorted(ds.starts, row, side="right") - 1)
            raise DatasetError(
                f"non-finite value (NaN or inf) at step {row - int(ds.starts[e])}",
                path=ds.source,
                episode=e,
                key=key,
            )
