"""Action-gain calibration of a fitted skill decoder (docs/skills.md, "Calibrated decoder").

A decoder trained on sampled posterior latents regresses toward the mean: on held-out
demonstrations its actions come out a few per cent short of the recorded ones, per dimension
(the least-squares slope of decoded on recorded, with the posterior mean as z). Under a
position servo whose target is re-based on the observed joints every step (FrankaKitchen), a
move a few per cent short every step integrates into a sag of centimetres over a skill, and the
arm misses the handles (docs/results/kitchen/kitchen.md). The calibration stores one gain per action
dimension, ``gain = 1 / slope``, fitted on the fit's held-out segments, in ``RUN/calibration.json``;
:meth:`nbdi.skills.train.LoadedSkills.load` folds it into the decoder's last layer, so that every
consumer (the probe, `nbdi rl`, both skill executors) runs the calibrated decoder with no code of
its own. ``best.pt`` itself is never changed, and removing the file restores the raw decoder.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np
import torch

if TYPE_CHECKING:
    from .data import SkillData
    from .model import SkillModel

CALIBRATION_FILE = "calibration.json"
GAIN_RANGE = (0.5, 2.0)  # a gain outside it means a dimension the decoder does not follow: left at 1


def action_gain(decoded: np.ndarray, recorded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension ``(gain, slope)`` for ``(N, a)`` decoded and recorded actions: ``slope`` the
    least-squares fit of ``decoded = slope * recorded`` through the origin, ``gain = 1 / slope``
    (1 where a dimension barely moves or its slope leaves :data:`GAIN_RANGE`)."""
    decoded, recorded = np.asarray(decoded, np.float64), np.asarray(recorded, np.float64)
    if decoded.shape != recorded.shape or decoded.ndim != 2:
        raise ValueError(f"decoded and recorded actions must both be (N, a), got {decoded.shape} and {recorded.shape}")
    power = (recorded * recorded).sum(0)
    cross = (decoded * recorded).sum(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(power > 1e-12 * len(recorded), cross / power, 1.0)
        gain = 1.0 / slope
    ok = np.isfinite(gain) & (gain >= GAIN_RANGE[0]) & (gain <= GAIN_RANGE[1])
    return np.where(ok, gain, 1.0), slope


def fold_action_gain(model: SkillModel, gain: np.ndarray) -> None:
    """Scale the action rows of the decoder's last linear layer by ``gain`` (in place): the
    decoded actions become ``gain * a``; a termination logit on the decoder is left as it was."""
    gain = np.asarray(gain, np.float32).reshape(-1)
    if gain.shape != (model.action_dim,):
        raise ValueError(f"action gain of shape {gain.shape}, the decoder has {model.action_dim} action dimensions")
    last = model.decoder[-1]
    g = torch.from_numpy(gain)
    with torch.no_grad():
        last.weight[:model.action_dim] *= g[:, None]
        last.bias[:model.action_dim] *= g


@torch.no_grad()
def held_out_actions(model: SkillModel, data: SkillData, segments: tuple[np.ndarray, np.ndarray, np.ndarray],
                     h: int) -> tuple[np.ndarray, np.ndarray]:
    """Decoded (posterior mean z) and recorded actions ``(N, a)`` on the valid steps of ``segments``."""
    model.eval()
    dec, rec = [], []
    for lo in range(0, len(segments[0]), 512):
        b = data.batch(*(a[lo:lo + 512] for a in segments), h)
        out = model.losses(b, sample=False)
        m = b["mask"]
        dec.append(out["pred_action"][m].numpy())
        rec.append(b["action"][m].numpy())
    return np.concatenate(dec), np.concatenate(rec)


def checkpoint_digest(run: str | Path) -> str:
    """SHA-256 of ``run/checkpoints/best.pt``: a calibration belongs to one checkpoint."""
    import hashlib

    return hashlib.sha256((Path(run) / "checkpoints" / "best.pt").read_bytes()).hexdigest()


def forget_calibration(run: str | Path) -> None:
    """Remove ``run/calibration.json`` (the fit wrote a new checkpoint: the gain was another's)."""
    (Path(run) / CALIBRATION_FILE).unlink(missing_ok=True)


def read_action_gain(run: str | Path, action_dim: int) -> Optional[np.ndarray]:
    """The gain in ``run/calibration.json``, or None without one; a clear error for a bad file."""
    import json

    path = Path(run) / CALIBRATION_FILE
    if not path.exists():
        return None
    try:
        saved = json.loads(path.read_text())
        gain = np.asarray(saved["action_gain"], np.float32)
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a calibration of `nbdi skills calibrate` ({e}); remove it or "
                         "run `nbdi skills calibrate` again") from e
    if gain.shape != (action_dim,) or not all(math.isfinite(float(g)) for g in gain):
        raise ValueError(f"{path}: action_gain must be {action_dim} finite numbers, got shape {gain.shape}")
    if saved.get("checkpoint_sha256") != checkpoint_digest(run):
        raise ValueError(f"{path}: fitted on another checkpoint than {Path(run) / 'checkpoints' / 'best.pt'}; "
                         f"run `nbdi skills calibrate {run}` again (or --remove it)")
    return gain
