"""Every validation path gives a clear error that names the file, the key and the problem."""

import h5py
import numpy as np
import pytest

from nbdi.data import DatasetError, TrajectoryDataset, load_dataset, save_dataset, validate
from tests.conftest import make_episodes


def _saved(tmp_path, eps, name="d.h5"):
    ds = TrajectoryDataset.from_episodes(eps, source=str(tmp_path / name))
    return save_dataset(ds, tmp_path / name)


def test_truncated_file(tmp_path):
    path = _saved(tmp_path, make_episodes(3, images=True))
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"cut.h5: cannot open: the file is truncated"):
        load_dataset(cut)


def test_not_hdf5(tmp_path):
    p = tmp_path / "x.h5"
    p.write_text("hello")
    with pytest.raises(DatasetError, match=r"x.h5: cannot open: not a readable HDF5 file"):
        load_dataset(p)


def test_missing_path(tmp_path):
    with pytest.raises(DatasetError, match="no such file or folder"):
        load_dataset(tmp_path / "nope.h5")


def test_unknown_format(tmp_path):
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["something"] = np.zeros(3)
    with pytest.raises(DatasetError, match="format not recognised; supported formats: native"):
        load_dataset(p)


def test_missing_required_key(tmp_path):
    eps = [{k: v for k, v in e.items() if k != "actions"} for e in make_episodes(2)]
    with pytest.raises(DatasetError, match=r"d.h5: key 'actions': missing required key"):
        load_dataset(_saved(tmp_path, eps))


def test_native_missing_index(tmp_path):
    path = _saved(tmp_path, make_episodes(2))
    with h5py.File(path, "a") as f:
        del f["episodes/lengths"]
    with pytest.raises(DatasetError, match=r"key 'episodes/lengths': missing"):
        load_dataset(path)


def test_mismatched_lengths_in_episode():
    eps = make_episodes(2)
    eps[1]["rewards"] = eps[1]["rewards"][:-2]
    with pytest.raises(DatasetError, match=r"episode 1: key 'rewards': length .* does not match"):
        TrajectoryDataset.from_episodes(eps)


def test_mismatched_rows_in_native_file(tmp_path):
    path = _saved(tmp_path, make_episodes(2))
    with h5py.File(path, "a") as f:
        r = f["steps/rewards"][...]
        del f["steps/rewards"]
        f["steps/rewards"] = r[:-1]
    with pytest.raises(DatasetError, match=r"key 'rewards': .* rows, but the episodes add up to"):
        load_dataset(path)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite(tmp_path, bad):
    eps = make_episodes(3)
    eps[2]["observations"][4, 1] = bad
    with pytest.raises(DatasetError, match=r"episode 2: key 'observations': non-finite value .* at step 4"):
        load_dataset(_saved(tmp_path, eps))


def test_wrong_dtypes():
    eps = make_episodes(2)
    for e in eps:
        e["observations"] = (e["observations"] * 10).astype(np.int32)
    with pytest.raises(DatasetError, match=r"key 'observations': dtype expected floating point, found int32"):
        validate(TrajectoryDataset.from_episodes(eps))
    eps = make_episodes(2, images=True)
    for e in eps:
        e["images"] = e["images"].astype(np.float32)
    with pytest.raises(DatasetError, match=r"key 'images': expected uint8 \(N, H, W, C\), found float32"):
        validate(TrajectoryDataset.from_episodes(eps))
    eps = make_episodes(2)
    for e in eps:
        e["terminals"] = e["terminals"].astype(np.float32)
    with pytest.raises(DatasetError, match=r"key 'terminals': expected a bool"):
        validate(TrajectoryDataset.from_episodes(eps))


def test_shape_mismatch_across_episodes():
    eps = make_episodes(2)
    eps[1]["observations"] = np.zeros((len(eps[1]["actions"]), 5), np.float32)
    with pytest.raises(DatasetError, match=r"episode 1: key 'observations': per-step shape \(5,\)"):
        TrajectoryDataset.from_episodes(eps)


def test_expected_shape():
    ds = TrajectoryDataset.from_episodes(make_episodes(2))
    with pytest.raises(DatasetError, match=r"key 'observations': per-step shape expected \(4,\), found \(3,\)"):
        validate(ds, expected_shapes={"observations": (4,)})


def test_empty_and_too_short_episodes(tmp_path):
    eps = make_episodes(3)
    eps[1] = {k: v[:0] for k, v in eps[1].items()}
    with pytest.raises(DatasetError, match=r"episode 1: empty: 0 steps"):
        load_dataset(_saved(tmp_path, eps))
    ds = TrajectoryDataset.from_episodes(make_episodes(3, min_len=5, max_len=5))
    with pytest.raises(DatasetError, match=r"episode 0: too short: 5 steps, expected at least 10"):
        validate(ds, min_episode_length=10)


def test_no_episodes():
    with pytest.raises(DatasetError, match="no episodes"):
        TrajectoryDataset.from_episodes([])


def test_valid_dataset_passes_unchanged():
    ds = TrajectoryDataset.from_episodes(make_episodes(4, images=True))
    assert validate(ds) is ds


def test_a_stage_says_which_keys_it_read_as_float32(tmp_path):
    """float64 observations and float16 actions are read as float32, and the fits' logs say so."""
    from nbdi.data import float32_conversions
    from nbdi.novelty.train import NoveltyFitConfig, fit_novelty
    from nbdi.rl.offline import OfflineFitConfig, fit_offline

    eps = make_episodes(4, min_len=6)
    for ep in eps:
        ep["observations"] = ep["observations"].astype(np.float64)
        ep["actions"] = ep["actions"].astype(np.float16)
    path = _saved(tmp_path, eps)
    ds = load_dataset(path)
    assert float32_conversions(ds) == ["observations: float64, read as float32", "actions: float16, read as float32"]
    ds.close()
    assert float32_conversions(load_dataset(_saved(tmp_path, make_episodes(2), "f32.h5"))) == []
    fit_novelty(NoveltyFitConfig(data=str(path), steps=2, eval_every=2, batch_size=4, state_novelty_steps=0),
                tmp_path / "nov", progress=False)
    fit_offline(OfflineFitConfig(data=str(path), algo="bc", steps=2, eval_every=2, batch_size=4), tmp_path / "off",
                progress=False)
    for run in ("nov", "off"):
        log = (tmp_path / run / "log.txt").read_text()
        assert "observations: float64, read as float32" in log and "actions: float16, read as float32" in log, run


def test_episodes_too_short_for_a_stage_are_one_line_naming_what_it_needs(tmp_path, capsys):
    from nbdi.cli import main

    rng = np.random.default_rng(0)
    eps = [{"observations": rng.standard_normal((1, 2)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (1, 1)).astype(np.float32)} for _ in range(4)]
    path = _saved(tmp_path, eps)
    commands = {
        "an episode of at least 2 steps": ["novelty", "fit", "--data", path, "--out", tmp_path / "n",
                                           "--set", "steps=2", "--set", "eval_every=2",
                                           "--set", "state_novelty_steps=0"],
        "episodes of at least H = 10 steps": ["skills", "fit", "--data", path, "--mode", "spirl", "--epochs", "1",
                                              "--out", tmp_path / "s", "--set", "steps_per_epoch=1"],
        "and the longest has 1 step(s)": ["offline", "fit", "--data", path, "--algo", "bc", "--out", tmp_path / "o",
                                          "--set", "steps=2", "--set", "eval_every=2"]}
    for needs, argv in commands.items():
        capsys.readouterr()
        assert main([str(a) for a in argv]) == 2, argv[:2]
        err = [ln for ln in capsys.readouterr().err.replace("\r", "\n").splitlines() if ln.startswith("nbdi:")]
        assert len(err) == 1 and needs in err[0] and str(path) in err[0], (argv[:2], err)
