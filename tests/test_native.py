import numpy as np
import pytest

from nbdi.data import DatasetError, NativeWriter, TrajectoryDataset, load_dataset, read_native, save_dataset
from tests.conftest import make_episodes


def test_native_round_trip_keeps_everything(tmp_path):
    eps = make_episodes(6, images=True)
    meta = [{"task": f"t{i}", "i": i} for i in range(6)]
    final = [{"observations": np.full(3, i, np.float32)} for i in range(6)]
    ds = TrajectoryDataset.from_episodes(eps, metadata=meta, final=final, attrs={"env": "x"})
    path = save_dataset(ds, tmp_path / "d.h5")
    back = load_dataset(path)
    assert back.attrs["format"] == "native" and back.attrs["env"] == "x"
    assert back.is_lazy  # opened lazily by default
    assert back.num_episodes == 6 and back.num_transitions == sum(len(e["actions"]) for e in eps)
    for i, ep in enumerate(eps):
        got = back.episode(i)
        assert set(got) == set(ep)
        for k in ep:
            np.testing.assert_array_equal(got[k], ep[k])
            assert got[k].dtype == ep[k].dtype
    assert back.metadata == meta
    np.testing.assert_array_equal(back.final["observations"][:, 0], np.arange(6))
    back.close()


def test_images_are_chunked_and_compressed(tmp_path):
    import h5py

    ds = TrajectoryDataset.from_episodes(make_episodes(3, images=True))
    save_dataset(ds, tmp_path / "d.h5")
    with h5py.File(tmp_path / "d.h5") as f:
        assert f["steps/images"].compression == "lzf"
        assert f["steps/images"].chunks is not None
        assert f["steps/observations"].chunks is not None


def test_lazy_load_selected_keys(tmp_path):
    ds = TrajectoryDataset.from_episodes(make_episodes(4, images=True))
    save_dataset(ds, tmp_path / "d.h5")
    lazy = read_native(tmp_path / "d.h5", lazy=True)
    lazy.load(["observations"])
    assert isinstance(lazy["observations"], np.ndarray)
    assert not isinstance(lazy["images"], np.ndarray)
    np.testing.assert_array_equal(lazy["images"][:], ds["images"])
    lazy.close()


def test_failed_write_leaves_no_file_and_keeps_old_one(tmp_path):
    target = tmp_path / "d.h5"
    save_dataset(TrajectoryDataset.from_episodes(make_episodes(2)), target)
    before = target.read_bytes()
    eps = make_episodes(2)
    bad = dict(eps[1])
    bad["actions"] = bad["actions"][:-1]  # mismatched length
    with pytest.raises(DatasetError, match="does not match the episode length"):
        with NativeWriter(target) as w:
            w.append(eps[0])
            w.append(bad)
    assert target.read_bytes() == before  # old file intact
    assert [p.name for p in tmp_path.iterdir()] == ["d.h5"]  # no temporary left behind


def test_subset_and_select():
    ds = TrajectoryDataset.from_episodes(make_episodes(5), metadata=[{"i": i} for i in range(5)])
    sub = ds.subset([3, 1])
    assert sub.metadata == [{"i": 3}, {"i": 1}]
    np.testing.assert_array_equal(sub.episode(0)["actions"], ds.episode(3)["actions"])
    assert ds.select(["observations", "actions"]).keys == ["observations", "actions"]


def test_every_writer_validates_before_it_publishes(tmp_path):
    """NativeWriter checks the complete file before moving it into place: a NaN leaves no file,
    no temporary, and an error naming the destination."""
    from nbdi.data import DatasetError
    from nbdi.data.native import NativeWriter

    out = tmp_path / "x.h5"
    with pytest.raises(DatasetError, match="x.h5: episode 0: key 'observations': non-finite.*was not written"):
        with NativeWriter(out) as w:
            w.append({"observations": np.array([[np.nan, 1.0]], np.float32), "actions": np.zeros((1, 2), np.float32)})
    assert list(tmp_path.iterdir()) == []
