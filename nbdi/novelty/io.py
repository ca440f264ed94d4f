"""Files written by ``nbdi novelty score`` and ``nbdi novelty label``: one HDF5 file each,
aligned row by row with the dataset they were computed on.

    attrs: nbdi_format = "novelty-scores" | "skill-labels", summary_json, data, model
    /steps/novelty            (N,) float32   NaN where a step has no successor
    /steps/decision_point     (N,) bool      labels only
    /steps/termination        (N,) int8      labels only: beta_t, the termination target
    /episodes/starts, lengths (E,) int64     the dataset's episode index, to check alignment
    /skills/episode, start, length, ended_by_rule   labels only: one row per skill
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import h5py
import numpy as np

from ..data import DatasetError
from ..data.native import open_hdf5
from ..io import atomic_path

if TYPE_CHECKING:
    from ..data.dataset import TrajectoryDataset
    from .labels import Segmentation


@dataclass
class SkillLabels:
    novelty: np.ndarray
    decision_point: np.ndarray
    termination: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    skill_episode: np.ndarray
    skill_start: np.ndarray  # within the episode
    skill_length: np.ndarray
    ended_by_rule: np.ndarray
    summary: dict
    path: str = ""

    def check_matches(self, ds: TrajectoryDataset) -> None:
        """Raise ``DatasetError`` unless these labels were made for ``ds``'s episodes."""
        if len(self.lengths) != ds.num_episodes or not np.array_equal(self.lengths, ds.lengths):
            raise DatasetError(f"labels are for {len(self.lengths)} episodes of lengths "
                               f"{self.lengths[:5].tolist()}..., the dataset has {ds.num_episodes} of "
                               f"{ds.lengths[:5].tolist()}... (labels made from another dataset?)",
                               path=self.path)


def _write_common(f, novelty, starts, lengths, fmt, summary, data, model):
    f.attrs["nbdi_format"] = fmt
    f.attrs["summary_json"] = json.dumps(summary)
    f.attrs["data"] = str(data)
    f.attrs["model"] = str(model)
    f.create_dataset("steps/novelty", data=np.asarray(novelty, dtype=np.float32))
    f.create_dataset("episodes/starts", data=np.asarray(starts, dtype=np.int64))
    f.create_dataset("episodes/lengths", data=np.asarray(lengths, dtype=np.int64))


def check_written(tmp: Path, target: str | Path) -> None:
    """Read a just-written scores / labels file back before it is published: every per-step array
    has one row per step of the episode index, the index is contiguous, and each skill lies inside
    its episode. ``DatasetError`` naming ``target`` (the file is then not published)."""
    def fail(what: str):
        raise DatasetError(f"not written: {what}", path=target)

    with h5py.File(tmp, "r") as f:
        starts, lengths = f["episodes/starts"][...], f["episodes/lengths"][...]
        n = int(lengths.sum())
        if len(starts) != len(lengths) or (lengths < 0).any() or \
                not np.array_equal(starts, np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(starts.dtype)):
            fail("the episode index is not contiguous (starts must be the running sum of the lengths)")
        for key in ("steps/novelty", "steps/decision_point", "steps/termination"):
            if key in f and len(f[key]) != n:
                fail(f"{key} has {len(f[key])} rows, the episode index {n} steps")
        if "skills/episode" in f:
            ep, start, length = f["skills/episode"][...], f["skills/start"][...], f["skills/length"][...]
            if not len(ep) == len(start) == len(length) == len(f["skills/ended_by_rule"]):
                fail("the skills/ arrays differ in length")
            episode_length = lengths[np.clip(ep, 0, len(lengths) - 1)] if len(lengths) else ep
            if len(ep) and ((ep < 0).any() or (ep >= len(lengths)).any() or (start < 0).any()
                            or (length < 1).any() or (start + length > episode_length).any()):
                fail("a skill lies outside its episode")


def write_scores(path: str | Path, novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, summary: dict,
                 data: str = "", model: str = "") -> Path:
    with atomic_path(path, suffix=".h5.tmp") as tmp:
        with h5py.File(tmp, "w") as f:
            _write_common(f, novelty, starts, lengths, "novelty-scores", summary, data, model)
        check_written(tmp, path)
    return Path(path)


def write_labels(path: str | Path, novelty: np.ndarray, starts: np.ndarray, lengths: np.ndarray, seg: Segmentation,
                 summary: dict, data: str = "", model: str = "") -> Path:
    ep = np.concatenate([np.full(len(s), e) for e, s in enumerate(seg.skill_starts)])
    with atomic_path(path, suffix=".h5.tmp") as tmp:
        with h5py.File(tmp, "w") as f:
            _write_common(f, novelty, starts, lengths, "skill-labels", summary, data, model)
            f.create_dataset("steps/decision_point", data=np.concatenate(seg.decision_points))
            f.create_dataset("steps/termination", data=np.concatenate(seg.terminations).astype(np.int8))
            f.create_dataset("skills/episode", data=ep.astype(np.int64))
            f.create_dataset("skills/start", data=np.concatenate(seg.skill_starts))
            f.create_dataset("skills/length", data=np.concatenate(seg.skill_lengths))
            f.create_dataset("skills/ended_by_rule", data=np.concatenate(seg.ended_by_rule))
        check_written(tmp, path)
    return Path(path)


def read_labels(path: str | Path) -> SkillLabels:
    with open_hdf5(path) as f:
        if f.attrs.get("nbdi_format") != "skill-labels":
            raise DatasetError(f"not an nbdi skill-labels file (nbdi_format = {f.attrs.get('nbdi_format')!r}; "
                               "make one with `nbdi novelty label`)", path=path)
        try:
            return SkillLabels(
                novelty=f["steps/novelty"][...], decision_point=f["steps/decision_point"][...],
                termination=f["steps/termination"][...], starts=f["episodes/starts"][...],
                lengths=f["episodes/lengths"][...], skill_episode=f["skills/episode"][...],
                skill_start=f["skills/start"][...], skill_length=f["skills/length"][...],
                ended_by_rule=f["skills/ended_by_rule"][...], summary=json.loads(f.attrs["summary_json"]),
                path=str(path))
        except KeyError as exc:
            raise DatasetError(f"missing {exc} (incomplete labels file)", path=path) from None


def read_scores(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, Optional[dict]]:
    with open_hdf5(path) as f:
        if f.attrs.get("nbdi_format") not in ("novelty-scores", "skill-labels"):
            raise DatasetError("not an nbdi novelty scores file", path=path)
        return (f["steps/novelty"][...], f["episodes/starts"][...], f["episodes/lengths"][...],
                json.loads(f.attrs.get("summary_json", "{}")))
