"""The scripted kitchen expert (driving env.step only), the ordered reward under real driving,
the task-order sampler and the collected dataset."""

import numpy as np
import pytest

from nbdi.collect.kitchen import (
    KitchenCollectConfig,
    collect_kitchen,
    run_episode,
    sample_tasks,
    valid_order,
)
from nbdi.collect.kitchen_expert import KitchenExpert, Style
from nbdi.data.kitchen_state import state30
from nbdi.envs.kitchen import ALL_TASKS, DOWNSTREAM_TASKS, KitchenTaskEnv


@pytest.mark.parametrize("task", ALL_TASKS)
def test_expert_completes_each_subtask(task):
    env = KitchenTaskEnv(tasks=[task], max_episode_steps=250)
    rng = np.random.default_rng(1)
    steps, meta, _ = run_episode(env, [task], Style(speed=0.9, jitter=0.01, warmup_steps=5), rng, seed=3,
                                 max_steps=250)
    assert meta["success"], meta
    assert steps["rewards"].sum() == 1 and steps["terminals"][-1]
    assert meta["length"] < 200  # one subtask takes 60-110 steps
    env.close()


def test_ordered_reward_driven_out_of_order():
    """The expert does the kettle first, then the microwave; the task is microwave -> kettle:
    the kettle does not count on its own, and both count in the step the microwave is done."""
    env = KitchenTaskEnv(tasks=["microwave", "kettle"], max_episode_steps=400)
    obs, info = env.reset(seed=0)
    expert = KitchenExpert(env, ["kettle", "microwave"], Style(), np.random.default_rng(0))
    rewards, kettle_done_at = [], None
    while (a := expert.act(obs)) is not None:
        obs, r, term, trunc, info = env.step(a)
        rewards.append(r)
        if kettle_done_at is None and "kettle" in info["tasks_done"]:
            kettle_done_at = len(rewards)
            assert info["completed_tasks"] == []
        if term or trunc:
            break
    assert term and info["completed_tasks"] == ["microwave", "kettle"]
    assert kettle_done_at is not None and sum(rewards[:kettle_done_at]) == 0
    assert rewards[-1] == 2 and sum(rewards) == 2
    env.close()


def test_expert_rejects_unknown_task():
    env = KitchenTaskEnv()
    with pytest.raises(ValueError, match="no script for"):
        KitchenExpert(env, ["toaster"])
    env.close()


def test_task_sampler_excludes_the_downstream_order():
    rng = np.random.default_rng(0)
    draws = [tuple(sample_tasks(rng)) for _ in range(3000)]
    assert tuple(DOWNSTREAM_TASKS) not in draws
    assert {len(d) for d in draws} == {3, 4}
    assert all(len(set(d)) == len(d) and set(d) <= set(ALL_TASKS) for d in draws)
    assert not any("hinge cabinet" in d and "slide cabinet" in d
                   and d.index("hinge cabinet") < d.index("slide cabinet") for d in draws)
    assert len(set(draws)) > 500  # varied orders
    assert not valid_order(DOWNSTREAM_TASKS) and valid_order(["kettle", "microwave", "bottom burner", "light switch"])


def test_collected_dataset(tmp_path, monkeypatch):
    from nbdi.data.formats import load_dataset

    cfg = KitchenCollectConfig(episodes=2, chunk=1, seed=5, action_noise=(0.1, 0.15), start_posture=0.15)
    summary = collect_kitchen(cfg, tmp_path / "k.h5", progress=False)
    assert summary["episodes"] == 2 and summary["success_rate"] == 1.0
    ds = load_dataset(tmp_path / "k.h5")
    for e in range(ds.num_episodes):
        ep, meta = ds.episode(e), ds.metadata[e]
        T = meta["length"]
        assert ep["observations"].shape == (T, 30) and ep["observations59"].shape == (T, 59)
        assert ep["actions"].shape == (T, 9) and np.abs(ep["actions"]).max() <= 1.0
        np.testing.assert_array_equal(ep["observations"], state30(ep["observations59"]))
        assert 3 <= len(meta["tasks"]) <= 4 and valid_order(meta["tasks"])
        # rewards: one per subtask of the episode, at the steps where its completed flag turns on
        assert ep["rewards"].sum() == len(meta["tasks"]) == len(meta["completed"])
        counted = ep["completed_tasks"]
        turned_on = np.diff(np.vstack([np.zeros((1, 7), bool), counted]).astype(int), axis=0).sum(1)
        np.testing.assert_array_equal(turned_on, ep["rewards"])
        idx = [ALL_TASKS.index(t) for t in meta["tasks"]]
        assert counted[-1, idx].all() and ep["tasks_done"][-1, idx].all()
        assert ep["terminals"][-1] and not ep["terminals"][:-1].any()
        # noise injection: the env ran the arm action plus noise while the fingers were open,
        # the expert's own action otherwise; the dataset's actions are the expert's
        assert 0.1 <= meta["action_noise"] <= 0.15
        executed, actions = ep["executed_actions"], ep["actions"]
        closed = actions[:, 7] <= 0
        np.testing.assert_array_equal(executed[closed], actions[closed])
        np.testing.assert_array_equal(executed[:, 7:], actions[:, 7:])
        diff = (executed - actions)[~closed, :7]
        assert 0.3 * meta["action_noise"] < diff.std() < 1.5 * meta["action_noise"]
    assert (tmp_path / "k.collect" / "summary.json").exists()
    # shared in the ecosystem's format: Minari, with the 59-d observation and the extras kept
    from nbdi.data.formats.minari_writer import write_minari
    from tests.test_formats import check_minari_export

    write_minari(tmp_path / "k.h5", tmp_path / "minari" / "kitchen-v0")
    check_minari_export(tmp_path / "k.h5", tmp_path / "minari" / "kitchen-v0", monkeypatch)


def test_arm_noise_statistics():
    """ArmNoise: AR(1) with the given stationary std and step correlation on the arm's 7 joints,
    none on the fingers, none while the fingers are closed; std 0 is the clean expert."""
    from nbdi.collect.kitchen import ArmNoise

    noise = ArmNoise(0.1, 0.8, np.random.default_rng(0))
    action = np.zeros(9)
    action[7:] = 1.0  # fingers open
    eps = np.array([noise(action) - action for _ in range(20_000)])
    assert np.all(eps[:, 7:] == 0)
    assert abs(eps[:, :7].std() - 0.1) < 0.005
    lag1 = np.mean([np.corrcoef(eps[:-1, j], eps[1:, j])[0, 1] for j in range(7)])
    assert abs(lag1 - 0.8) < 0.02
    closed = action.copy()
    closed[7:] = -1.0
    np.testing.assert_array_equal(noise(closed), closed)
    np.testing.assert_array_equal(ArmNoise(0.0, 0.8, np.random.default_rng(0))(action), action)


# ---------------------------------------------------------------- users' kitchen data
def _expert_episode(seed=0):
    env = KitchenTaskEnv(tasks=["microwave"], max_episode_steps=120)
    steps, _, final = run_episode(env, ["microwave"], Style(), np.random.default_rng(seed), seed=seed,
                                  max_steps=120)
    env.close()
    return steps, final


def test_d4rl_kitchen_file_maps_to_state30(tmp_path):
    """A D4RL-layout kitchen file (60-d: robot qpos, object qpos, goal; terminals/timeouts) converts
    to the 30-d state, the same as our own slicing of the simulator's observation."""
    import h5py

    from nbdi.data.formats import convert

    steps, _ = _expert_episode()
    goal = np.tile(np.linspace(-1, 1, 30, dtype=np.float32), (len(steps["actions"]), 1))
    obs60 = np.concatenate([steps["observations"], goal], axis=1)
    with h5py.File(tmp_path / "kitchen_mixed.hdf5", "w") as f:
        f["observations"] = obs60
        f["actions"] = steps["actions"]
        f["rewards"] = steps["rewards"]
        f["terminals"] = np.zeros(len(obs60), bool)
        timeouts = np.zeros(len(obs60), bool)
        timeouts[-1] = True
        f["timeouts"] = timeouts
    ds = convert(tmp_path / "kitchen_mixed.hdf5", tmp_path / "k.h5", state="kitchen30")
    ep = ds.episode(0)
    np.testing.assert_array_equal(ep["observations"], steps["observations"])
    assert ep["observations_original"].shape == (len(obs60), 60)


def test_minari_kitchen_dataset_maps_to_state30(tmp_path, monkeypatch):
    """A Minari dataset recorded on FrankaKitchen-v1 itself (dict observations whose
    ``observation`` is 59-d, as Minari's D4RL/kitchen datasets) converts to the 30-d state."""
    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from nbdi.data.formats import convert
    from nbdi.envs.robotics import import_robotics

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    import_robotics("gymnasium_robotics")
    env = gym.make("FrankaKitchen-v1", tasks_to_complete=["microwave"], max_episode_steps=12)
    def copy(o):  # the env reuses its observation buffers between steps
        return {k: copy(v) for k, v in o.items()} if isinstance(o, dict) else np.array(o, copy=True)

    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    o_list, a_list, r_list, te, tr = [copy(obs)], [], [], [], []
    for _ in range(12):
        a = env.action_space.sample()
        obs, r, term, trunc, _ = env.step(a)
        o_list.append(copy(obs))
        a_list.append(a)
        r_list.append(r)
        te.append(term)
        tr.append(trunc)
        if term or trunc:
            break

    def stack(items):
        if isinstance(items[0], dict):
            return {k: stack([o[k] for o in items]) for k in items[0]}
        return np.stack([np.array(o, copy=True) for o in items])

    buf = EpisodeBuffer(id=0, observations=stack(o_list), actions=np.stack(a_list), rewards=np.array(r_list),
                        terminations=np.array(te), truncations=np.array(tr), infos={})
    minari.create_dataset_from_buffers("test/kitchen-v0", [buf], env=env, algorithm_name="random")
    env.close()
    ds = convert("minari:test/kitchen-v0", tmp_path / "k.h5", state="kitchen30")
    ep = ds.episode(0)
    obs59 = np.stack([o["observation"] for o in o_list[:-1]])
    assert ep["observations"].shape == (len(a_list), 30)
    assert np.abs(np.diff(obs59[:, :9], axis=0)).max() > 1e-3  # the arm moved: distinct observations
    np.testing.assert_allclose(ep["observations"], state30(obs59), rtol=0, atol=1e-6)


def test_kitchen_state_map_rejects_other_shapes(tmp_path):
    from nbdi.data.errors import DatasetError
    from nbdi.data.formats import convert
    from nbdi.data.native import save_dataset
    from nbdi.data.synthetic import make_t_junction_dataset

    save_dataset(make_t_junction_dataset(2, 0), tmp_path / "t.h5")
    with pytest.raises(DatasetError, match="expected 30, 59 .* or 60"):
        convert(tmp_path / "t.h5", tmp_path / "k.h5", state="kitchen30")
    assert not (tmp_path / "k.h5").exists()  # nothing half-written


# ---------------------------------------------------------------- pictures
def test_filmstrip_renders_the_expert(tmp_path):
    from nbdi.analysis.kitchen_pictures import filmstrip

    r = filmstrip(tmp_path / "film.png", ["light switch"], frames=3)
    assert (tmp_path / "film.png").stat().st_size > 10_000
    assert list(r["events"].values()) == [["light switch"]]
    assert r["frames"][0] == 0 and max(r["events"]) in r["frames"]


def test_decision_points_near_subtask_ends_counts_by_hand():
    from types import SimpleNamespace

    from nbdi.analysis.kitchen_pictures import (
        completion_steps,
        decision_points_near_subtask_ends,
    )

    completed = np.zeros((40, 7), bool)
    completed[10:, 0] = True  # subtask 0 counts at step 10
    completed[30:, 3] = True  # subtask 3 at step 30
    assert completion_steps(completed) == {0: 10, 3: 30}
    dp = np.zeros(40, bool)
    dp[[12, 20]] = True  # 12 is within 5 steps of step 10, 20 is not; none near step 30
    ds = SimpleNamespace(num_episodes=1, episode=lambda e: {"completed_tasks": completed})
    labels = SimpleNamespace(starts=np.array([0]), lengths=np.array([40]), decision_point=dp)
    r = decision_points_near_subtask_ends(ds, labels, window=(-5, 5))
    assert r["subtask_ends"] == 2 and r["fraction"] == 0.5
    # windows: steps 5..15 (11 steps, 1 decision point) and 25..35 (11 steps, none)
    assert r["window_rate"] == pytest.approx(1 / 22) and r["overall_rate"] == pytest.approx(2 / 40)
    assert r["enrichment"] == pytest.approx((1 / 22) / (2 / 40))
    assert r["chance"] == pytest.approx(1 - (1 - 2 / 40) ** 11)


def test_shipped_home_postures_are_the_canonical_scene_solution():
    """The expert reads its home postures from the shipped table (solving them takes seconds per
    task); the table must be what the search finds on the canonical scene, for every task."""
    import json

    from nbdi.collect import kitchen_expert

    table = json.loads(kitchen_expert.HOME_POSTURES.read_text())
    assert sorted(table) == sorted(kitchen_expert.TASK_SCRIPTS)
    kitchen_expert._load_home_postures()
    cached = dict(kitchen_expert._HOMES)
    solved = kitchen_expert.solve_home_postures(["light switch"])
    # solving for the table leaves the expert's cache as it was
    homes = kitchen_expert._HOMES
    assert homes.keys() == cached.keys() and all(homes[k] is v for k, v in cached.items())
    q, flipped = solved["light switch"]
    np.testing.assert_allclose(q, table["light switch"]["posture"], atol=1e-6)
    assert flipped == table["light switch"]["flipped"]
