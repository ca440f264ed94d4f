"""The trajectory dataset: the one type every stage of nbdi reads.

Layout. All episodes are stored back to back in flat per-step arrays ("fields"), one per key,
each of shape ``(N, ...)`` where ``N`` is the total number of steps. Episode ``e`` occupies rows
``starts[e] : starts[e] + lengths[e]``. Step ``t`` of an episode pairs the observation ``s_t`` with
the action ``a_t`` taken there. Standard keys:

- ``observations`` (required): the state vector, float.
- ``actions`` (required): float (continuous) or integer (discrete).
- ``images``: uint8 ``(H, W, C)`` views, optional.
- ``rewards``, ``terminals``, ``truncations``: optional.
- any other per-step key (e.g. SPiRL's ``pad_mask``) is kept as is.

Per-episode data: ``metadata`` (one JSON-able dict per episode) and ``final`` (for a key, an
``(E, ...)`` array holding the observation reached after the last action, when the source had it:
Minari stores ``T + 1`` observations for ``T`` actions, and nothing is dropped).

A field may be a NumPy array (in memory) or an ``h5py.Dataset`` (lazy, read on demand), so a
dataset larger than RAM can still be sampled; ``load(keys)`` brings chosen keys into memory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import DatasetError

STANDARD_KEYS = ("observations", "actions", "images", "rewards", "terminals", "truncations")
REQUIRED_KEYS = ("observations", "actions")


def _key_order(key: str) -> tuple[int, str]:
    """Standard keys first, in their usual order; the rest alphabetically."""
    return (STANDARD_KEYS.index(key), "") if key in STANDARD_KEYS else (len(STANDARD_KEYS), key)


@dataclass
class TrajectoryDataset:
    """Episodes of observations, actions and optional extras, stored as flat per-step arrays."""

    fields: dict[str, Any]
    starts: np.ndarray
    lengths: np.ndarray
    metadata: list[dict] = field(default_factory=list)
    final: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    source: str | None = None  # where it was read from, for error messages
    _handle: Any = field(default=None, repr=False)  # open h5py.File backing lazy fields

    def __post_init__(self):
        self.starts = np.asarray(self.starts, dtype=np.int64)
        self.lengths = np.asarray(self.lengths, dtype=np.int64)
        if not self.metadata:
            self.metadata = [{} for _ in range(len(self.lengths))]

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_episodes(
        cls,
        episodes: Sequence[Mapping[str, Any]],
        metadata: Sequence[dict] | None = None,
        final: Sequence[Mapping[str, Any]] | None = None,
        attrs: Mapping[str, Any] | None = None,
        source: str | os.PathLike | None = None,
    ) -> "TrajectoryDataset":
        """Build a dataset from a list of ``{key: (T, ...) array}`` episodes.

        Every episode must have the same keys, with matching lengths inside an episode and
        matching trailing shapes and dtypes across episodes; anything else raises ``DatasetError``.
        """
        src = str(source) if source is not None else None
        if len(episodes) == 0:
            raise DatasetError("no episodes found (expected at least one)", path=src)
        keys = sorted(episodes[0].keys(), key=_key_order)
        lengths = []
        for e, ep in enumerate(episodes):
            if set(ep.keys()) != set(keys):
                raise DatasetError(
                    f"keys {sorted(ep.keys())} differ from episode 0's {sorted(keys)}",
                    path=src,
                    episode=e,
                )
            ep_len = None
            for k in keys:
                n = len(ep[k])
                if ep_len is None:
                    ep_len = n
                elif n != ep_len:
                    raise DatasetError(
                        f"length {n} does not match the episode length {ep_len} "
                        f"(of key '{keys[0]}')",
                        path=src,
                        episode=e,
                        key=k,
                    )
            lengths.append(ep_len)
        fields = {}
        for k in keys:
            parts = [np.asarray(ep[k]) for ep in episodes]
            ref = parts[0]
            for e, p in enumerate(parts):
                if p.shape[1:] != ref.shape[1:] or p.dtype != ref.dtype:
                    raise DatasetError(
                        f"per-step shape {p.shape[1:]} dtype {p.dtype} differs from episode 0's "
                        f"{ref.shape[1:]} {ref.dtype}",
                        path=src,
                        episode=e,
                        key=k,
                    )
            fields[k] = np.concatenate(parts, axis=0)
        lengths = np.asarray(lengths, dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        final_fields: dict[str, np.ndarray] = {}
        if final is not None:
            if len(final) != len(episodes):
                raise DatasetError(
                    f"{len(final)} final observations for {len(episodes)} episodes", path=src
                )
            for k in final[0].keys():
                final_fields[k] = np.stack([np.asarray(f[k]) for f in final])
        ds = cls(
            fields=fields,
            starts=starts,
            lengths=lengths,
            metadata=[dict(m) for m in metadata] if metadata is not None else [],
            final=final_fields,
            attrs=dict(attrs or {}),
            source=src,
        )
        return ds

    # ------------------------------------------------------------------ basic facts
    @property
    def num_episodes(self) -> int:
        return int(len(self.lengths))

    @property
    def num_transitions(self) -> int:
        """Total number of steps (rows), i.e. ``sum(lengths)``."""
        return int(self.lengths.sum())

    def __len__(self) -> int:
        return self.num_episodes

    @property
    def keys(self) -> list[str]:
        return list(self.fields.keys())

    def __contains__(self, key: str) -> bool:
        return key in self.fields

    def __getitem__(self, key: str):
        if key not in self.fields:
            raise DatasetError(
                f"no such key (the dataset has {sorted(self.fields)})", path=self.source, key=key
            )
        return self.fields[key]

    def step_shape(self, key: str) -> tuple[int, ...]:
        return tuple(self[key].shape[1:])

    def episode(self, index: int, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """One episode as ``{key: (T, ...) array}`` (read from disk when lazy)."""
        if not -self.num_episodes <= index < self.num_episodes:
            raise IndexError(f"episode {index} out of range ({self.num_episodes} episodes)")
        s, n = int(self.starts[index]), int(self.lengths[index])
        return {k: np.asarray(self.fields[k][s : s + n]) for k in (keys or self.keys)}

    def episode_ids(self) -> np.ndarray:
        """For each step, the index of its episode, shape ``(N,)``."""
        return np.repeat(np.arange(self.num_episodes), self.lengths)

    def describe(self) -> dict[str, Any]:
        """Summary used by ``nbdi data inspect``."""
        lengths = self.lengths
        return {
            "format": self.attrs.get("format", "memory"),
            "episodes": self.num_episodes,
            "transitions": self.num_transitions,
            "keys": {
                k: {"shape": list(v.shape), "step_shape": list(v.shape[1:]), "dtype": str(v.dtype)}
                for k, v in self.fields.items()
            },
            "episode_length": {
                "min": int(lengths.min()),
                "mean": float(lengths.mean()),
                "max": int(lengths.max()),
            },
            "final": {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in self.final.items()},
        }

    # ------------------------------------------------------------------ memory
    @property
    def is_lazy(self) -> bool:
        return any(not isinstance(v, np.ndarray) for v in self.fields.values())

    def load(self, keys: Iterable[str] | None = None) -> "TrajectoryDataset":
        """Read the given keys (default: all) into memory, in place; returns ``self``."""
        for k in keys if keys is not None else self.keys:
            if not isinstance(self[k], np.ndarray):
                self.fields[k] = np.asarray(self.fields[k][...])
        return self

    def select(self, keys: Iterable[str]) -> "TrajectoryDataset":
        """A view with only some keys (shares arrays)."""
        keys = list(keys)
        return TrajectoryDataset(
            fields={k: self[k] for k in keys},
            starts=self.starts,
            lengths=self.lengths,
            metadata=self.metadata,
            final={k: v for k, v in self.final.items() if k in keys},
            attrs=self.attrs,
            source=self.source,
            _handle=self._handle,
        )

    def subset(self, episodes: Sequence[int]) -> "TrajectoryDataset":
        """A new in-memory dataset holding the given episodes (e.g. a train/validation split)."""
        episodes = list(map(int, episodes))
        return TrajectoryDataset.from_episodes(
            [self.episode(e) for e in episodes],
            metadata=[self.metadata[e] for e in episodes],
            final=[{k: v[e] for k, v in self.final.items()} for e in episodes] if self.final else None,
            attrs=self.attrs,
            source=self.source,
        )

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ sampling
    def sample_windows(self, rng: np.random.Generator, batch_size: int, length: int, **kwargs: Any) -> dict[str, Any]:
        """Random windows of consecutive steps; see :func:`nbdi.data.sampling.sample_windows`."""
        from .sampling import sample_windows

        return sample_windows(self, rng, batch_size, length, **kwargs)

    def sample_transitions(self, rng: np.random.Generator, batch_size: int, **kwargs: Any) -> dict[str, np.ndarray]:
        """Random ``(s, a, s')`` triples; see :func:`nbdi.data.sampling.sample_transitions`."""
        from .sampling import sample_transitions

        return sample_transitions(self, rng, batch_size, **kwargs)
