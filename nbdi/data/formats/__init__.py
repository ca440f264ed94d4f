"""Readers for the demonstration formats users already have, behind one registry.

A format is a :class:`Format`: ``detect(path)`` says whether a path is in that format, and
``read(path)`` returns an :class:`EpisodeSource` that streams ``(episode, metadata, final)``
triples. ``load_dataset`` builds an in-memory :class:`TrajectoryDataset` from a source (or
opens a native file lazily); ``convert`` streams a source into a native file without holding
the whole dataset in memory. A new format is a new module plus one ``register_format`` call.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import TrajectoryDataset
from ..errors import DatasetError
from .registry import FORMATS, EpisodeSource, Format, register_format  # noqa: F401  (the package's API)


def detect_format(path: str | os.PathLike) -> str:
    """Name of the first registered format that recognises ``path``."""
    p = str(path)
    if not p.startswith("minari:") and not Path(p).exists():
        if os.path.islink(p):
            try:
                Path(p).resolve(strict=True)
            except RuntimeError:
                raise DatasetError("a symbolic link that loops back on itself", path=p) from None
            except OSError:
                pass
            raise DatasetError(f"a symbolic link to a missing target ({os.readlink(p)})", path=p)
        raise DatasetError("no such file or folder", path=p)
    if Path(p).is_file() and Path(p).suffix.lower() in (".h5", ".hdf5"):
        from ..native import open_hdf5

        open_hdf5(p).close()  # an unreadable/truncated HDF5 file gets its own clear error
    for fmt in FORMATS.values():
        if fmt.detect(p):
            return fmt.name
    for fmt in FORMATS.values():
        problem = fmt.diagnose(p) if fmt.diagnose is not None else None
        if problem:
            raise DatasetError(f"not readable as {fmt.name} ({fmt.description}): {problem}", path=p)
    known = ", ".join(f"{f.name} ({f.description})" for f in FORMATS.values())
    raise DatasetError(f"format not recognised; supported formats: {known}", path=p)


def _resolve(path, format: str | None) -> tuple[str, Format]:
    p = str(path)
    name = format or detect_format(p)
    if name not in FORMATS:
        raise DatasetError(f"unknown format '{name}' (choose from {sorted(FORMATS)})", path=p)
    return p, FORMATS[name]


def open_source(path: str | os.PathLike, format: str | None = None, **kwargs: Any) -> EpisodeSource:
    p, fmt = _resolve(path, format)
    src = fmt.read(p, **kwargs)
    src.attrs.setdefault("format", fmt.name)
    src.path = p
    return src


def load_dataset(path: str | os.PathLike, format: str | None = None, *, lazy: bool = True,
                 validate: bool = True, **kwargs: Any) -> TrajectoryDataset:
    """Read any supported format into a :class:`TrajectoryDataset`.

    Native files open lazily (``lazy=True``); other formats are read into memory (convert them
    to native first for data larger than RAM). With ``validate`` every check of
    :func:`nbdi.data.validation.validate` runs and a problem raises ``DatasetError``.
    """
    from ..native import read_native
    from ..validation import validate as _validate

    p, fmt = _resolve(path, format)
    if fmt.name == "native":
        ds = read_native(p, lazy=lazy)
    else:
        src = open_source(p, fmt.name, **kwargs)
        eps, metas, finals = [], [], []
        for ep, meta, final in src.episodes:
            eps.append(ep)
            metas.append(meta)
            finals.append(final)
        has_final = any(len(f) for f in finals)
        ds = TrajectoryDataset.from_episodes(eps, metadata=metas, final=finals if has_final else None,
                                             attrs=src.attrs, source=p)
    return _validate(ds) if validate else ds


STATE_MAPS = ("kitchen30",)


def _map_state(state: str, ep: dict, final: dict, where: str) -> tuple[dict, dict]:
    """``kitchen30``: ``observations`` become the paper's 30-d kitchen state (see
    :func:`nbdi.data.kitchen_state.kitchen_state30`); the originals are kept as ``observations_original``."""
    from ..kitchen_state import kitchen_state30

    ep, final = dict(ep), dict(final or {})
    for d in (ep, final):
        if "observations" in d:
            try:
                mapped = kitchen_state30(d["observations"])
            except ValueError as exc:
                raise DatasetError(str(exc), path=where, key="observations") from None
            d["observations_original"] = np.asarray(d["observations"])
            d["observations"] = mapped
    return ep, final


def convert(src_path: str | os.PathLike, dst_path: str | os.PathLike, format: str | None = None, *,
            compression: str | None = "lzf",
            progress: bool = False, state: str | None = None, **kwargs: Any) -> TrajectoryDataset:
    """Stream any supported format into a native file at ``dst_path`` (atomic), validate the
    result and return it (opened lazily). ``state="kitchen30"`` maps kitchen observations (D4RL's
    60-d, FrankaKitchen-v1 / Minari's 59-d) to the 30-d state on the way."""
    from ...progress import progress_bar
    from ..native import NativeWriter, read_native
    from ..validation import validate as _validate

    p, fmt = _resolve(src_path, format)
    src = open_source(p, fmt.name, **kwargs)
    attrs = dict(src.attrs)
    attrs.pop("format", None)
    attrs.setdefault("converted_from", fmt.name)
    attrs["converted_from_path"] = os.path.abspath(p) if not p.startswith("minari:") else p
    if state is not None:
        if state not in STATE_MAPS:
            raise ValueError(f"unknown state map '{state}'; known: {', '.join(STATE_MAPS)}")
        attrs["state"] = state
    def check(tmp: Path) -> None:
        """The converted file passes every check before it replaces anything at ``dst_path``."""
        try:
            converted = read_native(tmp, lazy=True)
            try:
                _validate(converted)
            finally:
                converted.close()
        except DatasetError as exc:
            raise DatasetError(f"{exc.problem} (after conversion; {dst_path} was left as it was)", path=p,
                               key=exc.key, episode=exc.episode) from None

    try:
        with NativeWriter(dst_path, attrs=attrs, compression=compression, validate=check) as w:
            for ep, meta, final in progress_bar(src.episodes, desc="converting", unit="ep",
                                                total=src.num_episodes, disable=not progress):
                if state is not None:
                    ep, final = _map_state(state, ep, final, str(p))
                w.append(ep, meta, final)
    except DatasetError as exc:
        if exc.path is not None and Path(exc.path) != Path(dst_path):
            raise
        # the writer's refusal of what the source holds (a zero-width key, no episodes): the source's problem
        raise DatasetError(exc.problem, path=p, key=exc.key, episode=exc.episode) from None
    return read_native(dst_path, lazy=True)


# the built-in formats register themselves on import; order is detection order
from . import native_format as _native  # noqa: E402,F401,I001
from . import d4rl as _d4rl  # noqa: E402,F401
from . import spirl as _spirl  # noqa: E402,F401
from . import minari_format as _minari  # noqa: E402,F401
