"""Minari datasets (the maintained successor of D4RL), read locally with the ``minari`` package.

A Minari dataset is named either by its folder (``.../<id>/`` holding ``data/metadata.json``,
or that ``data`` folder itself) or as ``minari:<dataset id>``, looked up under
``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``). Nothing is ever downloaded.

Minari stores ``T + 1`` observations for ``T`` actions: steps keep the first ``T`` and the last
one goes to ``final``. Dict observations are flattened with dots (``achieved_goal.kettle``): the
``observation`` entry (or, without one, the concatenation of all vector entries in sorted key
order, listed in ``attrs["observation_keys"]``) becomes ``observations``; the rest are kept as
``observations.<name>``. ``terminations`` becomes ``terminals``. Numeric ``infos`` entries are
kept as ``infos.<name>``, aligned with the step whose action produced them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DatasetError
from .registry import EpisodeSource, Format, register_format

PREFIX = "minari:"


def _data_dir(path: str) -> Path:
    if path.startswith(PREFIX):
        dataset_id = path[len(PREFIX):]
        root = os.environ.get("MINARI_DATASETS_PATH") or os.path.expanduser("~/.minari/datasets")
        d = Path(root) / dataset_id / "data"
        if not (d / "metadata.json").exists():
            raise DatasetError(f"Minari dataset '{dataset_id}' not found under MINARI_DATASETS_PATH={root} "
                               f"(expected {d}/metadata.json; nbdi never downloads)", path=path)
        return d
    p = Path(path)
    return p if (p / "metadata.json").exists() else p / "data"


def detect(path: str) -> bool:
    if path.startswith(PREFIX):
        return True
    p = Path(path)
    return p.is_dir() and ((p / "metadata.json").exists() or (p / "data" / "metadata.json").exists())


def _flatten(prefix: str, x: Any, out: dict[str, np.ndarray]) -> None:
    if isinstance(x, dict):
        for k in sorted(x):
            _flatten(f"{prefix}.{k}" if prefix else str(k), x[k], out)
    elif isinstance(x, (tuple, list)) and not isinstance(x, np.ndarray):
        for i, v in enumerate(x):
            _flatten(f"{prefix}.{i}" if prefix else str(i), v, out)
    else:
        out[prefix] = np.asarray(x)


def _split_observations(obs: Any) -> tuple[dict[str, np.ndarray], list[str]]:
    """``{field: (T+1, ...)}``: ``observations``, ``images`` and ``observations.<name>``."""
    if not isinstance(obs, (dict, tuple, list)):
        return {"observations": np.asarray(obs)}, []
    flat: dict[str, np.ndarray] = {}
    _flatten("", obs, flat)
    fields: dict[str, np.ndarray] = {}
    images = [k for k, v in flat.items() if v.dtype == np.uint8 and v.ndim == 4]
    if images:
        fields["images"] = flat.pop(images[0])
    if "observation" in flat:
        fields["observations"] = flat.pop("observation")
        used = ["observation"]
    else:
        used = [k for k, v in flat.items() if v.ndim <= 2 and np.issubdtype(v.dtype, np.number)]
        if not used:
            raise DatasetError(f"no vector observation among {sorted(flat)}", key="observations")
        fields["observations"] = np.concatenate(
            [flat[k].reshape(len(flat[k]), -1).astype(np.float32) for k in used], axis=1)
        for k in used:
            flat.pop(k)
    for k, v in flat.items():
        fields[f"observations.{k}"] = v
    return fields, used


def read(path: str) -> EpisodeSource:
    try:
        import minari
    except ImportError:  # pragma: no cover - minari is a core dependency
        raise DatasetError("reading Minari datasets needs the 'minari' package (pip install minari)",
                           path=path) from None
    data_dir = _data_dir(path)
    try:
        dataset = minari.MinariDataset(str(data_dir))
    except Exception as exc:
        raise DatasetError(f"cannot open Minari dataset at {data_dir} [{type(exc).__name__}: {exc}]",
                           path=path) from None
    attrs: dict[str, Any] = {"format": "minari", "dataset_id": dataset.spec.dataset_id}

    def minari_episodes():
        """Minari's episodes, a malformed one (a key missing, arrays its spaces cannot hold) as one
        error naming it: Minari reads an episode's arrays only when it is reached."""
        it = iter(dataset.iterate_episodes())
        for index in range(int(dataset.total_episodes)):
            try:
                yield next(it)
            except StopIteration:
                return
            except DatasetError:
                raise
            except Exception as exc:
                raise DatasetError(f"Minari cannot read this episode [{type(exc).__name__}: {exc}]", path=path,
                                   episode=index) from None

    def episodes():
        for ep in minari_episodes():
            obs_fields, used = _split_observations(ep.observations)
            attrs.setdefault("observation_keys", used)
            t = len(ep.actions) if not isinstance(ep.actions, dict) else None
            if t is None:
                raise DatasetError("dict action spaces are not supported", path=path, key="actions")
            step = {}
            final = {}
            for k, v in obs_fields.items():
                if len(v) != t + 1:
                    raise DatasetError(f"{len(v)} observations for {t} actions (expected {t + 1})",
                                       path=path, episode=int(ep.id), key=k)
                step[k], final[k] = v[:t], v[t]
            step["actions"] = np.asarray(ep.actions)
            step["rewards"] = np.asarray(ep.rewards)
            step["terminals"] = np.asarray(ep.terminations).astype(bool)
            step["truncations"] = np.asarray(ep.truncations).astype(bool)
            infos: dict[str, np.ndarray] = {}
            _flatten("", ep.infos or {}, infos)
            for k, v in infos.items():
                if v.dtype.kind in "biuf" and len(v) in (t, t + 1):
                    step[f"infos.{k}"] = v[-t:] if t else v[:0]
            yield step, {"minari_episode_id": int(ep.id)}, final

    return EpisodeSource(attrs=attrs, num_episodes=int(dataset.total_episodes), episodes=episodes())


register_format(Format("minari", "Minari dataset folder, or minari:<id> under MINARI_DATASETS_PATH",
                       detect, read))
