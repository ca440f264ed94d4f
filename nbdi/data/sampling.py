"""Vectorised sampling of windows and transitions that never cross an episode boundary.

Windows are drawn uniformly over all admissible *start positions* (not over episodes), so every
step of the data is equally likely to be seen. Index arithmetic is done on whole batches with
NumPy; in-memory fields are gathered with one fancy-index per key, lazy (HDF5) fields with one
contiguous slice read per window.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from .errors import DatasetError

if TYPE_CHECKING:
    from .dataset import TrajectoryDataset


def _draw_positions(
    rng: np.random.Generator, counts: np.ndarray, batch_size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``batch_size`` (episode, offset) pairs uniformly over ``sum(counts)`` positions,
    where episode ``e`` has ``counts[e]`` admissible offsets ``0 .. counts[e]-1``."""
    counts = np.maximum(counts, 0)
    cum = np.cumsum(counts)
    total = int(cum[-1]) if len(cum) else 0
    u = rng.integers(0, total, size=batch_size)
    episode = np.searchsorted(cum, u, side="right")
    offset = u - (cum[episode] - counts[episode])
    return episode, offset


def gather_windows(
    dataset: TrajectoryDataset,
    starts: np.ndarray,
    window_lengths: np.ndarray,
    length: int,
    keys: Iterable[str],
) -> dict[str, np.ndarray]:
    """Read windows ``[starts[b], starts[b] + window_lengths[b])`` (global step indices), padded
    to ``length`` with zeros. Returns ``{key: (B, length, ...)}`` plus ``mask`` ``(B, length)``,
    True on real steps. The caller guarantees the windows stay inside their episodes."""
    starts = np.asarray(starts, dtype=np.int64)
    window_lengths = np.asarray(window_lengths, dtype=np.int64)
    steps = np.arange(length)
    mask = steps[None, :] < window_lengths[:, None]
    full = bool(mask.all())
    idx = starts[:, None] + steps[None, :]
    if not full:
        # padded positions repeat the window's first row; they are zeroed after the gather
        idx = np.where(mask, idx, starts[:, None])
    out: dict[str, np.ndarray] = {}
    for k in keys:
        arr = dataset[k]
        if isinstance(arr, np.ndarray):
            batch = arr[idx]
        else:  # lazy h5py dataset: one contiguous read per window, straight into the batch
            batch = np.zeros((len(starts), length) + tuple(arr.shape[1:]), dtype=arr.dtype)
            for b, (s, n) in enumerate(zip(starts.tolist(), window_lengths.tolist())):
                arr.read_direct(batch, np.s_[s : s + n], np.s_[b, :n])
        if not full:
            batch[~mask] = 0
        out[k] = batch
    out["mask"] = mask
    return out


def sample_windows(
    dataset: TrajectoryDataset,
    rng: np.random.Generator,
    batch_size: int,
    length: int,
    *,
    keys: Sequence[str] | None = None,
    min_length: int | None = None,
) -> dict[str, Any]:
    """A batch of random windows of consecutive steps, never crossing an episode boundary.

    - Fixed length (``min_length=None``): every window has exactly ``length`` steps; episodes
      shorter than ``length`` contribute no window.
    - Variable length (``min_length=m``): a window starts anywhere that leaves at least ``m`` steps
      in its episode and runs for ``length`` steps or up to the episode's end, whichever comes
      first; the rest is zero padding, marked False in ``mask``.

    Returns ``{key: (B, length, ...)}``, ``mask (B, length)``, ``lengths (B,)``, ``episode (B,)``,
    ``start (B,)`` (offset inside the episode).
    """
    if length < 1:
        raise ValueError(f"window length must be >= 1, got {length}")
    keys = list(keys) if keys is not None else dataset.keys
    need = length if min_length is None else int(min_length)
    if not 1 <= need <= length:
        raise ValueError(f"min_length must be in [1, {length}], got {min_length}")
    lengths = dataset.lengths
    counts = lengths - need + 1
    if counts.max(initial=0) <= 0:
        raise DatasetError(
            f"no episode has the {need} steps a window needs (longest episode: "
            f"{int(lengths.max(initial=0))} steps)",
            path=dataset.source,
        )
    episode, offset = _draw_positions(rng, counts, batch_size)
    window_lengths = np.minimum(length, lengths[episode] - offset)
    batch = gather_windows(dataset, dataset.starts[episode] + offset, window_lengths, length, keys)
    batch.update(lengths=window_lengths, episode=episode, start=offset)
    return batch


def sample_transitions(
    dataset: TrajectoryDataset,
    rng: np.random.Generator,
    batch_size: int,
    *,
    keys: Sequence[str] = ("observations", "actions"),
    next_keys: Sequence[str] = ("observations",),
) -> dict[str, np.ndarray]:
    """Random transitions ``(s_t, a_t, s_{t+1})`` inside episodes.

    Returns ``{key: (B, ...)}`` for ``keys`` at step ``t`` and ``next_<key>`` for ``next_keys`` at
    ``t + 1``, plus ``episode`` and ``step``. The last step of an episode has no successor row and
    is not drawn.
    """
    counts = dataset.lengths - 1
    if counts.max(initial=0) <= 0:
        raise DatasetError(
            "no episode has two steps, so there is no (s, a, s') transition", path=dataset.source
        )
    episode, offset = _draw_positions(rng, counts, batch_size)
    t = dataset.starts[episode] + offset
    out: dict[str, np.ndarray] = {}
    for k in keys:
        out[k] = _take(dataset[k], t)
    for k in next_keys:
        out[f"next_{k}"] = _take(dataset[k], t + 1)
    out["episode"], out["step"] = episode, offset
    return out


def _take(arr, rows: np.ndarray) -> np.ndarray:
    if isinstance(arr, np.ndarray):
        return arr[rows]
    # h5py needs increasing, unique indices: read the sorted unique rows, then scatter back
    uniq, inverse = np.unique(rows, return_inverse=True)
    return np.asarray(arr[uniq])[inverse]
