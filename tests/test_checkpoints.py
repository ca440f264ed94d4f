"""Checkpoints load as data (nbdi.checkpoints): a run folder from elsewhere whose checkpoint carries
a pickled call is refused, one line and exit 2, before the call runs; the project's own checkpoints
load and resume as before; ``nbdi --trust-checkpoint`` opts in to full unpickling."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from nbdi.checkpoints import TRUST_ENV, UntrustedCheckpoint, load_checkpoint
from nbdi.cli import main
from nbdi.data import TrajectoryDataset, save_dataset


class Payload:
    """Unpickled in full, it creates the file ``marker`` (standing in for any code)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


def plant(path, marker) -> None:
    """``path``'s checkpoint with a payload added beside its data."""
    ck = torch.load(path, map_location="cpu", weights_only=True)
    ck["notes"] = Payload(marker)
    torch.save(ck, path)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One tiny run of each kind that writes checkpoints: novelty, skills, offline, rl."""
    root = tmp_path_factory.mktemp("ckpt")
    rng = np.random.default_rng(0)
    data = save_dataset(TrajectoryDataset.from_episodes(
        [{"observations": rng.standard_normal((24, 3)).astype(np.float32),
          "actions": rng.uniform(-1, 1, (24, 2)).astype(np.float32)} for _ in range(12)]), root / "t.h5")
    assert main(["novelty", "fit", "--data", str(data), "--out", str(root / "nov"), "--set", "steps=20",
                 "--set", "eval_every=20", "--set", "state_novelty_steps=0"]) == 0
    assert main(["skills", "fit", "--data", str(data), "--mode", "spirl", "--epochs", "1", "--max-skill-length", "4",
                 "--set", "steps_per_epoch=2", "--set", "batch_size=8", "--set", "val_segments=8",
                 "--out", str(root / "sk")]) == 0
    assert main(["offline", "fit", "--data", str(data), "--algo", "bc", "--out", str(root / "off"),
                 "--set", "steps=10", "--set", "eval_every=10"]) == 0
    assert main(["rl", "--env", "Pendulum-v1", "--method", "sac", "--out", str(root / "rl"), "--steps", "64",
                 "--envs", "2", "--set", "learning_starts=32", "--set", "log_interval=32", "--set", "eval_interval=64",
                 "--set", "eval_episodes=1", "--set", "keep_replay=true", "--set", "sac.batch_size=16",
                 "--set", "sac.update=analytic"]) == 0
    return root


def test_the_projects_checkpoints_load_as_data(runs):
    for path in ("nov/checkpoints/best.pt", "nov/checkpoints/last.pt", "sk/checkpoints/best.pt",
                 "sk/checkpoints/last.pt", "off/checkpoints/best.pt", "rl/checkpoints/last.pt",
                 "rl/checkpoints/policy.pt"):
        assert isinstance(load_checkpoint(runs / path), dict), path


@pytest.mark.parametrize("kind", ["novelty", "skills", "skills-resume", "offline", "rl-resume"])
def test_a_planted_payload_is_refused_and_never_runs(runs, tmp_path, kind, capsys, monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    marker = tmp_path / "ran"
    folder = tmp_path / kind
    src = {"novelty": "nov", "skills": "sk", "skills-resume": "sk", "offline": "off", "rl-resume": "rl"}[kind]
    import shutil

    shutil.copytree(runs / src, folder)
    data = str(runs / "t.h5")
    ckpt = folder / "checkpoints" / ("last.pt" if kind.endswith("resume") else "best.pt")
    plant(ckpt, marker)
    before = ckpt.read_bytes()
    argv = {"novelty": ["novelty", "label", "--model", str(folder), "--data", data, "--out", str(tmp_path / "l.h5")],
            "skills": ["skills", "calibrate", str(folder)],
            "skills-resume": ["skills", "fit", "--data", data, "--mode", "spirl", "--epochs", "2",
                              "--max-skill-length", "4", "--set", "steps_per_epoch=2", "--set", "batch_size=8",
                              "--set", "val_segments=8", "--out", str(folder), "--resume"],
            "offline": None,
            "rl-resume": ["rl", "--out", str(folder), "--resume", "--steps", "96"]}[kind]
    if argv is None:  # the offline policy is read by `nbdi rl --method bc-sac`, on an env of its shapes
        from nbdi.rl.offline import load_offline_policy

        with pytest.raises(UntrustedCheckpoint, match="--trust-checkpoint"):
            load_offline_policy(folder)
    else:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(ckpt) in err[0] and "--trust-checkpoint" in err[0], err
        assert "io.open" in err[0], err  # what it would have built (open pickles as io.open)
        assert "Traceback" not in err[0]
    assert not marker.exists()
    assert ckpt.read_bytes() == before


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_damaged_checkpoint_is_unreadable_not_untrusted(runs, tmp_path, damage, monkeypatch):
    """Bytes that are no checkpoint are one line saying so, without advice to trust the file."""
    from nbdi.checkpoints import UnreadableCheckpoint

    good = (runs / "nov" / "checkpoints" / "best.pt").read_bytes()
    path = tmp_path / "best.pt"
    path.write_bytes(b"not a checkpoint at all" if damage == "garbage" else good[: len(good) // 2])
    for trust in ("0", "1"):
        monkeypatch.setenv(TRUST_ENV, trust)
        with pytest.raises(UnreadableCheckpoint, match="not a readable checkpoint") as info:
            load_checkpoint(path)
        assert "--trust-checkpoint" not in str(info.value)


def test_trust_checkpoint_loads_in_full(runs, tmp_path, monkeypatch):
    """Opted in, the file is unpickled with what it carries (so the refusal is what protects)."""
    marker = tmp_path / "ran"
    path = tmp_path / "best.pt"
    path.write_bytes((runs / "nov" / "checkpoints" / "best.pt").read_bytes())
    plant(path, marker)
    monkeypatch.setenv(TRUST_ENV, "1")
    load_checkpoint(path)
    assert marker.exists()
    monkeypatch.delenv(TRUST_ENV)
    marker.unlink()
    with pytest.raises(UntrustedCheckpoint):
        load_checkpoint(path)
    assert not marker.exists() and os.environ.get(TRUST_ENV) is None
