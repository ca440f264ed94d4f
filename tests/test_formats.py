"""Readers of the formats users already have: SPiRL folders, D4RL-style HDF5, Minari."""


import h5py
import numpy as np
import pytest

from nbdi.data import DatasetError, convert, detect_format, load_dataset
from tests.conftest import SPIRL_SAMPLE, make_episodes


# ---------------------------------------------------------------- SPiRL
def write_spirl_folder(root, episodes):
    for i, ep in enumerate(episodes):
        d = root / f"batch_{i // 3 + 1}"
        d.mkdir(parents=True, exist_ok=True)
        with h5py.File(d / f"rollout_{i % 3}.h5", "w") as f:
            g = f.create_group("traj0")
            g["states"] = ep["observations"]
            g["actions"] = ep["actions"]
            g["images"] = ep["images"]
            g["pad_mask"] = np.ones(len(ep["actions"]))
            f["traj_per_file"] = 1


def test_spirl_folder_round_trip(tmp_path):
    eps = make_episodes(7, images=True)
    write_spirl_folder(tmp_path / "spirl", eps)
    assert detect_format(tmp_path / "spirl") == "spirl"
    ds = load_dataset(tmp_path / "spirl")
    assert ds.num_episodes == 7
    # natural order: batch_1/rollout_0..2, batch_2/..., so episode i is the i-th written
    for i, ep in enumerate(eps):
        np.testing.assert_array_equal(ds.episode(i)["observations"], ep["observations"])
        np.testing.assert_array_equal(ds.episode(i)["images"], ep["images"])
    assert ds.metadata[4]["file"] == "batch_2/rollout_1.h5"
    native = convert(tmp_path / "spirl", tmp_path / "n.h5")
    np.testing.assert_array_equal(native["actions"][:], ds["actions"])
    assert native.attrs["converted_from"] == "spirl"
    native.close()


def test_spirl_missing_key_is_named(tmp_path):
    d = tmp_path / "batch_1"
    d.mkdir()
    with h5py.File(d / "rollout_0.h5", "w") as f:
        f.create_group("traj0")["actions"] = np.zeros((5, 2), np.float32)
        f["traj_per_file"] = 1
    with pytest.raises(DatasetError, match=r"rollout_0.h5: key 'traj0/states': missing"):
        load_dataset(tmp_path)


@pytest.mark.skipif(not SPIRL_SAMPLE.exists(), reason=f"real SPiRL sample not at {SPIRL_SAMPLE}")
def test_real_spirl_maze_sample():
    files = sorted(SPIRL_SAMPLE.rglob("rollout_*.h5"))
    file_lengths = []
    for p in files:
        with h5py.File(p) as f:
            file_lengths.append(f["traj0/states"].shape[0])
    ds = load_dataset(SPIRL_SAMPLE)
    assert ds.attrs["format"] == "spirl"
    assert ds.num_episodes == 10
    assert ds.step_shape("observations") == (4,)
    assert ds.step_shape("actions") == (2,)
    assert ds.step_shape("images") == (32, 32, 3)
    assert ds["images"].dtype == np.uint8 and ds["observations"].dtype == np.float32
    assert sorted(ds.lengths.tolist()) == sorted(file_lengths)
    assert ds.num_transitions == sum(file_lengths)


# ---------------------------------------------------------------- D4RL
def write_d4rl(path, episodes, trailing=0):
    cat = {k: np.concatenate([e[k] for e in episodes]) for k in ("observations", "actions", "rewards")}
    terms, touts = [], []
    for i, e in enumerate(episodes):
        t = np.zeros(len(e["actions"]), bool)
        o = np.zeros(len(e["actions"]), bool)
        (t if i % 2 == 0 else o)[-1] = True  # alternate terminal / timeout endings
        terms.append(t)
        touts.append(o)
    n_extra = trailing
    with h5py.File(path, "w") as f:
        for k, v in cat.items():
            f[k] = np.concatenate([v, v[:n_extra]])
        f["terminals"] = np.concatenate(terms + [np.zeros(n_extra, bool)])
        f["timeouts"] = np.concatenate(touts + [np.zeros(n_extra, bool)])
        f["infos/qpos"] = np.concatenate([cat["observations"], cat["observations"][:n_extra]])
        f["metadata/policy/weight"] = np.zeros((3, 3))


def test_d4rl_split_at_terminals_and_timeouts(tmp_path):
    eps = make_episodes(5)
    write_d4rl(tmp_path / "d4rl.hdf5", eps, trailing=3)
    assert detect_format(tmp_path / "d4rl.hdf5") == "d4rl"
    ds = load_dataset(tmp_path / "d4rl.hdf5")
    # 5 flagged episodes + the 3 trailing unflagged steps kept as a 6th, marked
    assert ds.lengths.tolist() == [len(e["actions"]) for e in eps] + [3]
    assert ds.metadata[-1]["ends_at_file_end"] is True
    assert "ends_at_file_end" not in ds.metadata[0]
    for i, ep in enumerate(eps):
        got = ds.episode(i)
        np.testing.assert_array_equal(got["observations"], ep["observations"])
        assert got["terminals"][-1] == (i % 2 == 0) and got["truncations"][-1] == (i % 2 == 1)
        assert not got["terminals"][:-1].any()
    assert "infos.qpos" in ds and ds.attrs["skipped_keys"] == ["metadata/policy/weight"]
    native = convert(tmp_path / "d4rl.hdf5", tmp_path / "n.h5")
    assert native.num_transitions == ds.num_transitions
    native.close()


def test_d4rl_mismatched_rows(tmp_path):
    with h5py.File(tmp_path / "bad.hdf5", "w") as f:
        f["observations"] = np.zeros((10, 3), np.float32)
        f["actions"] = np.zeros((9, 2), np.float32)
        f["terminals"] = np.zeros(10, bool)
    with pytest.raises(DatasetError, match=r"bad.hdf5: key 'actions': 9 rows, expected 10"):
        load_dataset(tmp_path / "bad.hdf5")


def test_d4rl_without_episode_flags(tmp_path):
    with h5py.File(tmp_path / "bad.hdf5", "w") as f:
        f["observations"] = np.zeros((10, 3), np.float32)
        f["actions"] = np.zeros((10, 2), np.float32)
    with pytest.raises(DatasetError, match="terminals.*timeouts"):
        load_dataset(tmp_path / "bad.hdf5")


# ---------------------------------------------------------------- Minari
@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def _make_minari(dataset_id, n_episodes, dict_obs=False):
    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    env = gym.make("Pendulum-v1", max_episode_steps=15)
    if dict_obs:
        from gymnasium.wrappers import TransformObservation

        space = gym.spaces.Dict({"observation": env.observation_space,
                                 "goal": gym.spaces.Box(-1, 1, (2,), np.float32)})
        env = TransformObservation(env, lambda o: {"observation": o, "goal": np.zeros(2, np.float32)}, space)
    buffers, raw = [], []
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=ep)
        env.action_space.seed(ep)
        o_list, a_list, r_list, te, tr = [obs], [], [], [], []
        for _ in range(15):
            a = env.action_space.sample()
            obs, r, term, trunc, _ = env.step(a)
            for store, value in ((o_list, obs), (a_list, a), (r_list, r), (te, term), (tr, trunc)):
                store.append(value)
            if term or trunc:
                break
        if dict_obs:
            observations = {k: np.stack([o[k] for o in o_list]) for k in o_list[0]}
        else:
            observations = np.stack(o_list)
        buffers.append(EpisodeBuffer(id=ep, observations=observations, actions=np.stack(a_list),
                                     rewards=np.array(r_list), terminations=np.array(te),
                                     truncations=np.array(tr), infos={}))
        raw.append((o_list, a_list, r_list))
    minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="random")
    return raw


def test_minari_round_trip(minari_root, tmp_path):
    raw = _make_minari("test/pendulum-v0", 3)
    for spec in ("minari:test/pendulum-v0", str(minari_root / "test" / "pendulum-v0")):
        assert detect_format(spec) == "minari"
        ds = load_dataset(spec)
        assert ds.num_episodes == 3 and ds.lengths.tolist() == [15, 15, 15]
        for i, (o, a, r) in enumerate(raw):
            got = ds.episode(i)
            np.testing.assert_allclose(got["observations"], np.stack(o[:-1]), rtol=1e-6)
            np.testing.assert_allclose(got["actions"], np.stack(a), rtol=1e-6)
            np.testing.assert_allclose(got["rewards"], np.array(r), rtol=1e-6)
            np.testing.assert_allclose(ds.final["observations"][i], o[-1], rtol=1e-6)
        assert ds["truncations"][ds.starts + ds.lengths - 1].all()
    native = convert("minari:test/pendulum-v0", tmp_path / "n.h5")
    np.testing.assert_array_equal(native.final["observations"], ds.final["observations"])
    native.close()


def test_minari_dict_observations(minari_root):
    _make_minari("test/dictpend-v0", 2, dict_obs=True)
    ds = load_dataset("minari:test/dictpend-v0")
    assert ds.step_shape("observations") == (3,)
    assert ds.step_shape("observations.goal") == (2,)


def test_minari_missing_dataset_never_downloads(minari_root):
    with pytest.raises(DatasetError, match="not found under MINARI_DATASETS_PATH.*never downloads"):
        load_dataset("minari:nope/nothing-v0")


def test_a_failed_convert_leaves_the_destination_as_it_was(tmp_path, episodes):
    """Convert validates the converted file before it replaces anything: with --force over a good
    file, a source that fails the checks (NaN observations) leaves the good file, no temporary
    file, and an error naming the source."""
    from nbdi.cli import main

    good, bad, dst = tmp_path / "good.h5", tmp_path / "bad.hdf5", tmp_path / "out.h5"
    write_d4rl(good, episodes)
    convert(good, dst)
    before = dst.read_bytes()
    broken = [dict(e) for e in episodes]
    broken[1]["observations"] = broken[1]["observations"].copy()
    broken[1]["observations"][2, 0] = np.nan
    write_d4rl(bad, broken)
    with pytest.raises(DatasetError, match="bad.hdf5.*left as it was"):
        convert(bad, dst)
    assert main(["data", "convert", str(bad), str(dst), "--force"]) == 2
    assert dst.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.hdf5", "good.h5", "out.h5"]


def test_convert_checks_a_native_index_as_inspect_does(tmp_path, episodes, capsys):
    """A native file whose episode index is inconsistent (starts that overlap) is refused by
    convert with the same message as inspect, and nothing is written."""
    from nbdi.cli import main
    from nbdi.data import save_dataset
    from nbdi.data.dataset import TrajectoryDataset

    src, dst = tmp_path / "src.h5", tmp_path / "dst.h5"
    save_dataset(TrajectoryDataset.from_episodes(episodes), src)
    with h5py.File(src, "r+") as f:
        starts = f["episodes/starts"][...]
        starts[2] -= 1  # overlaps episode 1: rows duplicated, the last row lost
        f["episodes/starts"][...] = starts
    with pytest.raises(DatasetError, match="episode 2: episode start .* does not follow"):
        load_dataset(src)
    messages = []
    for argv in (["data", "inspect", str(src)], ["data", "convert", str(src), str(dst)]):
        assert main(argv) == 2
        messages.append(capsys.readouterr().err.strip())
    assert messages[0] == messages[1] and "does not follow" in messages[0] and not dst.exists()


# ---------------------------------------------------------------- export to Minari
def check_minari_export(src, folder, monkeypatch) -> None:
    """``src`` written as the Minari dataset ``folder`` opens with ``minari.load_dataset`` and holds
    the same episodes: T + 1 observations (the last one the native final), actions, rewards,
    flags, per-step extras as infos and the episode metadata as options."""
    import json

    import minari

    src_ds = load_dataset(src)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(folder.parent))
    dataset = minari.load_dataset(folder.name)
    assert dataset.total_episodes == src_ds.num_episodes and dataset.total_steps == src_ds.num_transitions
    images = "images" in src_ds
    for i, ep in enumerate(dataset.iterate_episodes()):
        want = src_ds.episode(i)
        as_dict = isinstance(ep.observations, dict)  # with images or other final keys
        assert as_dict == (len(src_ds.final) > 1)
        obs = ep.observations["observation"] if as_dict else ep.observations
        np.testing.assert_array_equal(obs[:-1], want["observations"])
        np.testing.assert_array_equal(obs[-1], src_ds.final["observations"][i])
        if images:
            np.testing.assert_array_equal(ep.observations["images"][:-1], want["images"])  # lossless
        np.testing.assert_array_equal(ep.actions, want["actions"])
        np.testing.assert_array_equal(ep.rewards, want["rewards"])
        np.testing.assert_array_equal(ep.terminations, want["terminals"])
        np.testing.assert_array_equal(ep.truncations, want["truncations"])
        for k in set(want) - {"observations", "images", "actions", "rewards", "terminals", "truncations"}:
            if k in src_ds.final:
                np.testing.assert_array_equal(ep.observations[k][:-1], want[k])
            else:
                np.testing.assert_array_equal(ep.infos[k][1:], want[k])
    with h5py.File(folder / "data" / "main_data.hdf5") as f:
        assert json.loads(f["episode_0"].attrs["options/nbdi_metadata"]) == json.loads(
            json.dumps(src_ds.metadata[0], default=str))
    # and nbdi reads it back
    back = load_dataset(str(folder))
    np.testing.assert_array_equal(back["observations"], src_ds["observations"])
    np.testing.assert_array_equal(back["actions"], src_ds["actions"])


def test_maze_data_exports_to_minari(tmp_path, monkeypatch, capsys):
    from nbdi.cli import main
    from nbdi.collect.maze import MazeCollectConfig, collect_maze

    src = tmp_path / "maze.h5"
    collect_maze(MazeCollectConfig(episodes=3, episodes_per_maze=2, max_episode_steps=80), src, progress=False)
    dst = tmp_path / "minari" / "maze-v0"
    assert main(["data", "convert", str(src), str(dst), "--to", "minari"]) == 0
    assert "minari.load_dataset('maze-v0')" in capsys.readouterr().out
    check_minari_export(src, dst, monkeypatch)
    # an existing output needs --overwrite; a folder name that is no Minari id is named
    assert main(["data", "convert", str(src), str(dst), "--to", "minari"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["data", "convert", str(src), str(dst), "--to", "minari", "--overwrite"]) == 0
    assert main(["data", "convert", str(src), str(tmp_path / "maze"), "--to", "minari"]) == 2
    assert "not a Minari dataset id" in capsys.readouterr().err and not (tmp_path / "maze").exists()
    assert sorted(p.name for p in dst.parent.iterdir()) == ["maze-v0"]  # no temporary left
