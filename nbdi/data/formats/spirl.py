"""SPiRL rollout folders: ``batch_*/rollout_*.h5``, each with groups ``traj0 .. traj{n-1}``
(``traj_per_file`` at the root) holding ``states (T, d) f32``, ``actions (T, a) f32``,
optional ``images (T, H, W, 3) u8`` and ``pad_mask (T,)``.

``states`` becomes ``observations``; every other per-step array keeps its name, so SPiRL's
``pad_mask`` (0 on the final, action-less step of maze rollouts) is preserved and episode lengths
equal the files'. A single rollout file can be read too.
"""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np

from ..errors import DatasetError
from ..native import open_hdf5
from .registry import EpisodeSource, Format, register_format

_RENAME = {"states": "observations"}


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(p))]


def rollout_files(path: str | Path) -> list[Path]:
    p = Path(path)
    if p.is_file():
        return [p]
    return sorted(p.rglob("rollout_*.h5"), key=_natural_key)


def _looks_like_rollout(f) -> bool:
    return "traj0" in f and "actions" in f["traj0"]


def detect(path: str) -> bool:
    p = Path(path)
    if p.is_dir():
        return len(rollout_files(p)) > 0
    if p.is_file() and p.suffix in (".h5", ".hdf5"):
        try:
            with open_hdf5(p) as f:
                return _looks_like_rollout(f)
        except DatasetError:
            return False
    return False


def read(path: str) -> EpisodeSource:
    files = rollout_files(path)
    if not files:
        raise DatasetError("no rollout_*.h5 files found in this folder", path=path)
    root = Path(path) if Path(path).is_dir() else Path(path).parent

    def episodes():
        for file in files:
            with open_hdf5(file) as f:
                n = int(f["traj_per_file"][()]) if "traj_per_file" in f else \
                    len([k for k in f if k.startswith("traj") and k[4:].isdigit()])
                for i in range(n):
                    name = f"traj{i}"
                    if name not in f:
                        raise DatasetError(f"missing group (traj_per_file says {n})", path=file, key=name)
                    g = f[name]
                    if not isinstance(g, h5py.Group):
                        raise DatasetError("expected a group of per-step arrays (states, actions, ...), found "
                                           "a dataset", path=file, key=name)
                    for required in ("states", "actions"):
                        if required not in g:
                            raise DatasetError(f"missing (found {sorted(g.keys())})", path=file,
                                               key=f"{name}/{required}")
                    ep = {}
                    for k in g:
                        if not hasattr(g[k], "shape"):
                            continue
                        try:
                            ep[_RENAME.get(k, k)] = np.asarray(g[k][...])
                        except OSError as exc:
                            raise DatasetError(f"cannot read (truncated or corrupt?) [{exc}]",
                                               path=file, key=f"{name}/{k}") from None
                    lens = {k: len(v) for k, v in ep.items()}
                    if len(set(lens.values())) != 1:
                        raise DatasetError(f"mismatched lengths {lens} (expected all equal)",
                                           path=file, key=name)
                    meta = {"file": str(file.relative_to(root)) if file != root else file.name,
                            "group": name}
                    yield ep, meta, {}

    return EpisodeSource(attrs={"format": "spirl"}, num_episodes=None, episodes=episodes())


register_format(Format("spirl", "SPiRL rollout folder batch_*/rollout_*.h5", detect, read))
