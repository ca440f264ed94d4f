"""nbdi's native on-disk format: one HDF5 file.

Layout (version 1)::

    /                  attrs: nbdi_format="trajectories", nbdi_format_version=1, attrs_json
    /steps/<key>       (N, ...) per-step arrays, chunked along N; images compressed (lzf)
    /episodes/starts   (E,) int64   first row of each episode
    /episodes/lengths  (E,) int64
    /episodes/metadata (E,) JSON strings, one dict per episode
    /final/<key>       (E, ...) observation after the last action, when the source had it

Files are opened lazily: the per-step arrays stay on disk as ``h5py.Dataset`` objects until a
sampler reads the rows it needs, so a dataset larger than RAM can still be sampled. Writes are
streamed episode by episode into a temporary file that is renamed into place when complete.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import h5py
import numpy as np

from ..interrupts import raise_if_interrupted
from ..io import atomic_path
from .dataset import TrajectoryDataset
from .errors import DatasetError
from .validation import check_step_shape, validate

FORMAT_NAME = "trajectories"
FORMAT_VERSION = 1
_CHUNK_BYTES = 256 * 1024  # target size of one uncompressed HDF5 chunk
# Compressed chunks are kept small: a random 31-step window decodes every chunk it touches, so
# 16-row image chunks decode ~2x less than 85-row ones (measured: 24 vs 12 batches/s, lzf).
_COMPRESSED_CHUNK_BYTES = 48 * 1024
_CACHE_BYTES = 64 * 1024 * 1024  # per-file chunk cache when reading
_CACHE_SLOTS = 100_003  # a prime well above the number of cached chunks (HDF5's advice)


def _chunk_rows(row_shape: tuple, itemsize: int, compressed: bool = False) -> int:
    row_bytes = max(1, int(np.prod(row_shape, dtype=np.int64)) * itemsize)
    target = _COMPRESSED_CHUNK_BYTES if compressed else _CHUNK_BYTES
    return int(max(1, min(1 << 16, target // row_bytes)))


def _compression_for(key: str, dtype: np.dtype, row_shape: tuple, compression: str | None):
    # images (and any uint8 block) compress well; float vectors hardly do and decode cost matters
    if compression and (key == "images" or (dtype == np.uint8 and len(row_shape) >= 2)):
        return compression
    return None


class NativeWriter:
    """Append episodes one at a time; the file appears at ``path`` only on a clean ``close``."""

    def __init__(self, path: str | os.PathLike, attrs: Mapping[str, Any] | None = None,
                 compression: str | None = "lzf", validate: Callable[[Path], None] | None = None):
        # validate(tmp): called on the complete temporary file before it is moved into place (by
        # default every check of nbdi.data.validation); an exception there removes it and leaves
        # ``path`` as it was
        self.validate = validate if validate is not None else check_written
        self.path = Path(path)
        self.attrs = dict(attrs or {})
        self.compression = compression
        self._ctx = atomic_path(self.path, suffix=".h5.tmp")
        self._tmp = self._ctx.__enter__()
        self._file = h5py.File(self._tmp, "w")
        self._steps = self._file.create_group("steps")
        self._keys: list[str] | None = None
        self._final_keys: list[str] | None = None
        self._lengths: list[int] = []
        self._metadata: list[str] = []
        self._finals: dict[str, list[np.ndarray]] = {}
        self._rows = 0

    def append(self, episode: Mapping[str, Any], metadata: Mapping | None = None,
               final: Mapping[str, Any] | None = None) -> None:
        raise_if_interrupted()  # an interrupt that h5py's callbacks swallowed stops the write here
        e = len(self._lengths)
        arrays = {k: np.asarray(v) for k, v in episode.items()}
        for k in arrays:
            if "/" in k:
                raise DatasetError("key names may not contain '/'", path=self.path, key=k)
        if self._keys is None:
            for k, a in arrays.items():
                if a.ndim == 0:
                    raise DatasetError("expected an array with one row per step, found a scalar", path=self.path, key=k)
                check_step_shape(a.shape[1:], path=self.path, key=k)
            self._keys = list(arrays)
            for k, a in arrays.items():
                compression = _compression_for(k, a.dtype, a.shape[1:], self.compression)
                rows = _chunk_rows(a.shape[1:], a.dtype.itemsize, compressed=compression is not None)
                self._steps.create_dataset(
                    k, shape=(0,) + a.shape[1:], maxshape=(None,) + a.shape[1:], dtype=a.dtype,
                    chunks=(rows,) + a.shape[1:], compression=compression,
                )
        elif set(arrays) != set(self._keys):
            raise DatasetError(f"keys {sorted(arrays)} differ from episode 0's {sorted(self._keys)}",
                               path=self.path, episode=e)
        n = len(arrays[self._keys[0]])
        for k in self._keys:
            a, d = arrays[k], self._steps[k]
            if len(a) != n:
                raise DatasetError(f"length {len(a)} does not match the episode length {n}",
                                   path=self.path, episode=e, key=k)
            if a.shape[1:] != d.shape[1:] or a.dtype != d.dtype:
                raise DatasetError(
                    f"per-step shape {a.shape[1:]} dtype {a.dtype} differs from episode 0's "
                    f"{d.shape[1:]} {d.dtype}", path=self.path, episode=e, key=k)
            d.resize(self._rows + n, axis=0)
            d[self._rows:] = a
        final = dict(final or {})
        if self._final_keys is None:
            self._final_keys = list(final)
        elif set(final) != set(self._final_keys):
            raise DatasetError(f"final-observation keys {sorted(final)} differ from episode 0's "
                               f"{sorted(self._final_keys)}", path=self.path, episode=e)
        for k, v in final.items():
            self._finals.setdefault(k, []).append(np.asarray(v))
        self._rows += n
        self._lengths.append(n)
        self._metadata.append(json.dumps(dict(metadata or {}), default=_json_default))

    def close(self) -> None:
        """Write the episode index and move the file into place."""
        try:
            if not self._lengths:
                raise DatasetError("no episodes to write (expected at least one)", path=self.path)
            lengths = np.asarray(self._lengths, dtype=np.int64)
            f = self._file
            f.attrs["nbdi_format"] = FORMAT_NAME
            f.attrs["nbdi_format_version"] = FORMAT_VERSION
            f.attrs["attrs_json"] = json.dumps(self.attrs, default=_json_default)
            g = f.create_group("episodes")
            g.create_dataset("lengths", data=lengths)
            g.create_dataset("starts", data=np.concatenate([[0], np.cumsum(lengths)[:-1]]))
            g.create_dataset("metadata", data=np.array(self._metadata, dtype=object),
                             dtype=h5py.string_dtype())
            if self._finals:
                fg = f.create_group("final")
                for k, parts in self._finals.items():
                    fg.create_dataset(k, data=np.stack(parts))
            f.close()
            try:
                self.validate(self._tmp)
            except DatasetError as exc:
                if exc.path is None or Path(exc.path) != self._tmp:
                    raise
                raise DatasetError(f"{exc.problem} ({self.path} was not written)", path=self.path, key=exc.key,
                                   episode=exc.episode) from None
        except BaseException as exc:
            self.abort(exc)
            raise
        self._ctx.__exit__(None, None, None)

    def abort(self, exc: BaseException | None = None) -> None:
        """Discard the temporary file; nothing appears at ``path``."""
        try:
            self._file.close()
        except Exception:
            pass
        err = exc or RuntimeError("aborted")
        try:
            self._ctx.__exit__(type(err), err, None)
        except BaseException:
            pass

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is None:
            self.close()
        else:
            self.abort(exc)
        return False


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def save_dataset(ds: TrajectoryDataset, path: str | os.PathLike, *, compression: str | None = "lzf",
                 progress: bool = False) -> Path:
    """Write ``ds`` in the native format (atomically); returns the path."""
    from ..progress import progress_bar

    attrs = dict(ds.attrs)
    if attrs.get("format", "native") != "native":
        attrs["converted_from"] = attrs.pop("format")
    attrs.pop("format", None)
    with NativeWriter(path, attrs=attrs, compression=compression) as w:
        for e in progress_bar(range(ds.num_episodes), desc="writing", unit="ep", disable=not progress):
            w.append(ds.episode(e), ds.metadata[e], {k: v[e] for k, v in ds.final.items()})
    return Path(path)


def write_episodes(episodes: Iterable[tuple[Mapping, Mapping | None, Mapping | None]],
                   path: str | os.PathLike, *, attrs: Mapping | None = None,
                   compression: str | None = "lzf") -> Path:
    """Stream ``(episode, metadata, final)`` triples into a native file (atomically)."""
    with NativeWriter(path, attrs=attrs, compression=compression) as w:
        for ep, meta, final in episodes:
            w.append(ep, meta, final)
    return Path(path)


def check_written(path: Path) -> None:
    """Every check of :func:`nbdi.data.validation.validate` on a written native file."""
    ds = read_native(path, lazy=True)
    try:
        validate(ds)
    finally:
        ds.close()


def is_native(path: str | os.PathLike) -> bool:
    p = Path(path)
    if not p.is_file():
        return False
    try:
        with h5py.File(p, "r") as f:
            return f.attrs.get("nbdi_format") == FORMAT_NAME
    except OSError:
        return False


def open_hdf5(path: str | os.PathLike, **kwargs: Any) -> h5py.File:
    """``h5py.File(path, 'r')`` with errors that name the file and say what went wrong."""
    p = Path(path)
    if not p.exists():
        raise DatasetError("no such file", path=p)
    try:
        return h5py.File(p, "r", **kwargs)
    except OSError as exc:
        reason = str(exc)
        hint = "the file is truncated (incomplete copy or interrupted write?)" if "truncated" in reason \
            else "not a readable HDF5 file (corrupt, truncated or another format?)"
        raise DatasetError(f"cannot open: {hint} [{reason}]", path=p) from None


def read_native(path: str | os.PathLike, *, lazy: bool = True) -> TrajectoryDataset:
    """Open a native file. With ``lazy=True`` per-step arrays stay on disk until sampled."""
    f = open_hdf5(path, rdcc_nbytes=_CACHE_BYTES, rdcc_nslots=_CACHE_SLOTS)
    try:
        if f.attrs.get("nbdi_format") != FORMAT_NAME:
            raise DatasetError("not an nbdi trajectories file (root attribute 'nbdi_format' "
                               f"expected '{FORMAT_NAME}', found {f.attrs.get('nbdi_format')!r})", path=path)
        version = int(f.attrs.get("nbdi_format_version", -1))
        if version > FORMAT_VERSION:
            raise DatasetError(f"format version {version} is newer than this nbdi reads "
                               f"({FORMAT_VERSION}); upgrade nbdi", path=path)
        for key in ("steps", "episodes/starts", "episodes/lengths", "episodes/metadata"):
            if key not in f:
                raise DatasetError("missing (the file is incomplete or not written by nbdi)",
                                   path=path, key=key)
        for key in ("steps", "final"):
            if key in f and not isinstance(f[key], h5py.Group):
                raise DatasetError("expected a group of per-step arrays, found a dataset", path=path, key=key)
            for name in f[key] if key in f else ():
                if not isinstance(f[key][name], h5py.Dataset):
                    raise DatasetError("expected an array, found a group", path=path, key=f"{key}/{name}")
        try:
            fields = {k: f["steps"][k] for k in f["steps"]}
            if not lazy:
                fields = {k: v[...] for k, v in fields.items()}
            starts = f["episodes/starts"][...]
            lengths = f["episodes/lengths"][...]
            metadata = [json.loads(m) for m in f["episodes/metadata"].asstr()[...]]
            final = {k: f["final"][k][...] for k in f["final"]} if "final" in f else {}
            attrs = json.loads(f.attrs.get("attrs_json", "{}"))
        except (OSError, KeyError, ValueError) as exc:
            raise DatasetError(f"cannot read the file's contents (corrupt or truncated?) [{exc}]",
                               path=path) from None
    except BaseException:
        f.close()
        raise
    attrs["format"] = "native"  # what was read; a converted file keeps "converted_from"
    ds = TrajectoryDataset(fields=fields, starts=starts, lengths=lengths, metadata=metadata,
                           final=final, attrs=attrs, source=str(path), _handle=f if lazy else None)
    if not lazy:
        f.close()
    try:
        # the episode index (and keys, dtypes, counts) as inspect checks it, for every reader of
        # the file; the scan for NaN / Inf is left to load_dataset's validation
        validate(ds, check_finite=False)
    except DatasetError:
        ds.close()
        raise
    return ds
