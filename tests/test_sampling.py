import numpy as np
import pytest

from nbdi.data import DatasetError, TrajectoryDataset, read_native, save_dataset
from tests.conftest import make_episodes


def _indexed_dataset(lengths):
    """Observations hold (episode, step) so a window's provenance can be checked exactly."""
    eps = []
    for e, n in enumerate(lengths):
        obs = np.stack([np.full(n, e), np.arange(n)], axis=1).astype(np.float32)
        eps.append({"observations": obs, "actions": obs.copy()})
    return TrajectoryDataset.from_episodes(eps)


def test_fixed_windows_never_cross_episodes():
    ds = _indexed_dataset([3, 10, 31, 40, 7])
    rng = np.random.default_rng(0)
    b = ds.sample_windows(rng, 2000, 8)
    obs = b["observations"]
    assert obs.shape == (2000, 8, 2) and b["mask"].all()
    assert (obs[:, :, 0] == obs[:, :1, 0]).all()  # one episode per window
    assert (np.diff(obs[:, :, 1], axis=1) == 1).all()  # consecutive steps
    np.testing.assert_array_equal(obs[:, 0, 0], b["episode"])
    np.testing.assert_array_equal(obs[:, 0, 1], b["start"])
    assert set(np.unique(b["episode"])) == {1, 2, 3}  # episodes shorter than 8 give no window
    # uniform over start positions: episode e has len-8+1 of them (3, 24, 33)
    counts = np.bincount(b["episode"], minlength=5)[[1, 2, 3]] / 2000
    np.testing.assert_allclose(counts, np.array([3, 24, 33]) / 60, atol=0.04)


def test_variable_windows_pad_and_mask():
    ds = _indexed_dataset([3, 10, 4])
    rng = np.random.default_rng(1)
    b = ds.sample_windows(rng, 1000, 6, min_length=2)
    obs, mask, lengths = b["observations"], b["mask"], b["lengths"]
    np.testing.assert_array_equal(mask.sum(1), lengths)
    assert (lengths >= 2).all() and (lengths <= 6).all()
    assert (obs[~mask] == 0).all()  # padding is zeros
    ep_len = ds.lengths[b["episode"]]
    np.testing.assert_array_equal(lengths, np.minimum(6, ep_len - b["start"]))
    for i in range(50):
        n = lengths[i]
        assert (obs[i, :n, 0] == b["episode"][i]).all()
        np.testing.assert_array_equal(obs[i, :n, 1], b["start"][i] + np.arange(n))
    assert 0 in b["episode"]  # the 3-step episode is used in variable mode


def test_no_episode_long_enough():
    ds = _indexed_dataset([3, 4])
    with pytest.raises(DatasetError, match="no episode has the 10 steps a window needs .longest episode: 4"):
        ds.sample_windows(np.random.default_rng(0), 4, 10)


def test_transitions_are_consecutive_within_episodes():
    ds = _indexed_dataset([1, 5, 9])
    b = ds.sample_transitions(np.random.default_rng(0), 3000)
    s, s2 = b["observations"], b["next_observations"]
    assert (s[:, 0] == s2[:, 0]).all() and (s2[:, 1] - s[:, 1] == 1).all()
    assert (s[:, 0] != 0).all()  # a 1-step episode has no transition
    assert set(np.unique(s[:, 1]).astype(int)) == set(range(8))


def test_lazy_sampling_matches_memory(tmp_path):
    ds = TrajectoryDataset.from_episodes(make_episodes(8, images=True, min_len=10, max_len=30))
    save_dataset(ds, tmp_path / "d.h5")
    lazy = read_native(tmp_path / "d.h5", lazy=True)
    assert lazy.is_lazy
    for kwargs in ({}, {"min_length": 3}):
        a = ds.sample_windows(np.random.default_rng(5), 32, 12, **kwargs)
        b = lazy.sample_windows(np.random.default_rng(5), 32, 12, **kwargs)
        for k in ("images", "observations", "mask"):
            np.testing.assert_array_equal(a[k], b[k])
    a = ds.sample_transitions(np.random.default_rng(2), 64, next_keys=("observations", "images"))
    b = lazy.sample_transitions(np.random.default_rng(2), 64, next_keys=("observations", "images"))
    np.testing.assert_array_equal(a["next_images"], b["next_images"])
    lazy.close()


def test_same_seed_same_batches():
    ds = _indexed_dataset([20, 30, 40])
    a = ds.sample_windows(np.random.default_rng(7), 16, 5)
    b = ds.sample_windows(np.random.default_rng(7), 16, 5)
    c = ds.sample_windows(np.random.default_rng(8), 16, 5)
    np.testing.assert_array_equal(a["observations"], b["observations"])
    assert not np.array_equal(a["observations"], c["observations"])
