"""Writing Minari datasets: any supported format -> a Minari dataset folder, with Minari's own
writer, so that the demonstrations nbdi generates open in other tools (``nbdi data convert SRC DST
--to minari``). The reader is :mod:`nbdi.data.formats.minari_format`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DatasetError

STEP_KEYS = ("actions", "rewards", "terminals", "truncations")
DATASET_ID_HELP = "NAME-vN or NAMESPACE/NAME-vN"


def _observation_fields(step: dict, final: dict, where: str, episode: int) -> dict[str, np.ndarray]:
    """The per-step keys that have a final entry are observations: ``(T + 1, ...)`` arrays, named as
    Minari names them (``observations`` -> ``observation``)."""
    if "observations" not in step:
        raise DatasetError("no 'observations' key", path=where, episode=episode, key="observations")
    fields = {}
    for k, v in step.items():
        if k in STEP_KEYS or k not in final:
            continue
        if k == "observations" or k == "images" or not k.startswith("observations."):
            name = {"observations": "observation"}.get(k, k)
        else:
            name = k[len("observations."):]
        fields[name] = np.concatenate([np.asarray(v), np.asarray(final[k])[None]], axis=0)
    if "observation" not in fields:
        raise DatasetError("Minari stores T + 1 observations for T actions and this episode has no final "
                           "observation (the state after its last action)", path=where, episode=episode,
                           key="observations")
    return fields


def _space_of(x: np.ndarray, low: float = -np.inf, high: float = np.inf):
    import gymnasium as gym

    if x.dtype == np.uint8:
        return gym.spaces.Box(0, 255, x.shape[1:], np.uint8)
    dtype = np.float32 if x.dtype.kind == "f" else x.dtype
    return gym.spaces.Box(low, high, x.shape[1:], dtype)


def _episode_buffer(step: dict, meta: dict, final: dict, where: str, episode: int):
    import json

    from minari.data_collector.episode_buffer import EpisodeBuffer

    obs = _observation_fields(step, final, where, episode)
    t = len(step["actions"])
    infos = {}
    for k, v in step.items():
        if k in STEP_KEYS or k in final or k.startswith("observations") or k == "images":
            continue
        v = np.asarray(v)
        # Minari records an info at reset and after each step: T + 1 rows, the reset's first
        infos[k[len("infos."):] if k.startswith("infos.") else k] = np.concatenate([np.zeros_like(v[:1]), v])
    terminals = np.asarray(step.get("terminals", np.zeros(t, bool)), bool)
    truncations = np.asarray(step.get("truncations", np.zeros(t, bool)), bool)
    return EpisodeBuffer(
        observations=obs if len(obs) > 1 else obs["observation"], actions=np.asarray(step["actions"]),
        rewards=np.asarray(step.get("rewards", np.zeros(t, np.float32)), np.float64),
        terminations=terminals, truncations=truncations, infos=infos or None,
        options={"nbdi_metadata": json.dumps(meta, default=str)} if meta else None)


def _create_dataset(dataset_id: str, buffers: list, root: Path, bounded: bool, attrs: dict, where: str):
    """``minari.create_dataset_from_buffers`` into ``root / dataset_id`` (Minari writes under
    ``MINARI_DATASETS_PATH``, set to ``root`` for the call), spaces from the first episode."""
    import warnings

    import gymnasium as gym
    import minari

    obs, actions = buffers[0].observations, buffers[0].actions
    observation_space = (_space_of(obs) if isinstance(obs, np.ndarray) else
                         gym.spaces.Dict({k: _space_of(v) for k, v in obs.items()}))
    action_space = _space_of(actions, -1.0, 1.0) if bounded else _space_of(actions)
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # minari's reminders of the optional metadata
            return minari.create_dataset_from_buffers(
                dataset_id, buffers, observation_space=observation_space, action_space=action_space,
                algorithm_name=str(attrs.get("generator", "nbdi")), author="nbdi",
                description=f"converted by nbdi from {where} ({attrs.get('format', 'native')}); attributes: {attrs}",
                jpeg_encoding=False)
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def write_minari(src_path: str | os.PathLike, dst: str | os.PathLike, *, dataset_id: str | None = None,
                 format: str | None = None, overwrite: bool = False, progress: bool = False,
                 chunk_episodes: int = 32) -> Path:
    """Write the dataset at ``src_path`` (any supported format) as a Minari dataset in the folder
    ``dst`` with Minari's own writer (``minari.create_dataset_from_buffers``, then
    ``update_dataset_from_buffer`` a chunk of episodes at a time, so data larger than RAM converts).

    ``dataset_id`` defaults to ``dst``'s folder name, which must then read ``NAME-vN``; with
    ``MINARI_DATASETS_PATH`` set to ``dst``'s parent, ``minari.load_dataset(dataset_id)`` opens it
    (``minari.MinariDataset(dst / "data")`` opens it anywhere). Observations: ``observations`` is
    Minari's ``observation`` (with ``images`` and the other keys that have a final entry, a Dict
    observation); per-step keys without a final entry (``executed_actions``, ``tasks_done``, ...)
    are ``infos``; per-episode metadata is the episode's ``options["nbdi_metadata"]`` (JSON).
    Images are stored losslessly. ``dst`` appears only once complete."""
    import contextlib
    import shutil
    import tempfile

    from ...progress import progress_bar
    from . import open_source

    try:
        from minari.dataset.minari_dataset import parse_dataset_id
    except ImportError:  # pragma: no cover - minari is a core dependency
        raise DatasetError("writing Minari datasets needs the 'minari' package (pip install minari)",
                           path=str(dst)) from None
    dst = Path(dst)
    dataset_id = dataset_id or dst.name
    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):  # minari raises TypeError for an id without a version
        raise DatasetError(f"'{dataset_id}' is not a Minari dataset id ({DATASET_ID_HELP}, e.g. maze-v0): name "
                           "the output folder so or pass --dataset-id", path=str(dst)) from None
    if dst.exists() and not overwrite:
        raise DatasetError("output exists; pass --overwrite to replace it", path=str(dst))
    src = open_source(src_path, format)
    where = str(src_path)
    dst.parent.mkdir(parents=True, exist_ok=True)
    root = Path(tempfile.mkdtemp(prefix=f".{dst.name}.{os.getpid()}.", dir=dst.parent))
    try:
        dataset = None
        chunk: list = []
        bounded: bool | None = None  # [-1, 1] actions when every action of the first episode is inside

        def flush() -> None:
            nonlocal dataset
            if not chunk:
                return
            if dataset is None:
                dataset = _create_dataset(dataset_id, chunk, root, bool(bounded), src.attrs, where)
            else:
                dataset.update_dataset_from_buffer(chunk)
            chunk.clear()

        for i, (step, meta, final) in enumerate(progress_bar(src.episodes, desc="converting", unit="ep",
                                                             total=src.num_episodes, disable=not progress)):
            buf = _episode_buffer(dict(step), dict(meta or {}), dict(final or {}), where, i)
            inside = bool(np.all(np.abs(buf.actions) <= 1.0))
            if bounded is None:
                bounded = inside
            elif bounded and not inside:
                raise DatasetError("actions leave [-1, 1] after the first episode, whose actions set the action "
                                   "space's bounds", path=where, episode=i, key="actions")
            chunk.append(buf)
            if len(chunk) >= chunk_episodes:
                flush()
        flush()
        if dataset is None:
            raise DatasetError("no episodes to write", path=where)
        written = root / dataset_id
        if dst.exists():
            old_dst = Path(tempfile.mkdtemp(prefix=f".{dst.name}.old.", dir=dst.parent))
            os.replace(dst, old_dst / dst.name)
            os.replace(written, dst)
            shutil.rmtree(old_dst)
        else:
            os.replace(written, dst)
        return dst
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(root)
