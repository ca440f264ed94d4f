"""The scripted kitchen expert (driving env.step only), the ordered reward under real driving,
the task-order sampler and the collected dataset."""

import numpy as np
import pytest

from nbdi.collect.kitchen import KitchenCollectConfig, collect_kitchen, run_episode, sample_tasks, valid_order
from nbdi.collect.kitchen_expert import KitchenExpert, Style
from nbdi.envs.kitchen import ALL_TASKS, DOWNSTREAM_TASKS, KitchenTaskEnv, state30


@pytest.mark.parametrize("task", ALL_TASKS)
def test_expert_completes_each_subtask(task):
    env = KitchenTaskEnv(tasks=[task], max_episode_steps=250)
    rng = np.random.default_rng(1)
    steps, meta, final = run_episode(env, [task], Style(speed=0.9, jitter=0.01, warmup_steps=5), rng, seed=3,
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


def test_collected_dataset(tmp_path):
    from nbdi.data.formats import load_dataset

    cfg = KitchenCollectConfig(episodes=2, chunk=1, seed=5)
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
    assert (tmp_path / "k.collect" / "summary.json").exists()
