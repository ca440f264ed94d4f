"""The runs the README calls deterministic: the same seed on the same machine gives the same
metrics (timings aside), and the kitchen collection does not depend on its number of workers."""

import h5py
import numpy as np

from nbdi.data import save_dataset
from nbdi.data.synthetic import make_t_junction_dataset
from nbdi.runs import read_metrics

TIMING = ("elapsed_s", "env_steps_per_s", "updates_per_s")


def _same_rows(a, b) -> None:
    rows_a, rows_b = read_metrics(a), read_metrics(b)
    assert len(rows_a) == len(rows_b) > 0
    for x, y in zip(rows_a, rows_b):
        assert {k: v for k, v in x.items() if k not in TIMING} == {k: v for k, v in y.items() if k not in TIMING}


def test_rl_same_seed_same_metrics(tmp_path):
    from nbdi.rl.sac import SACConfig
    from nbdi.rl.train import RLConfig, train_rl

    # the analytic update: no compile in the test (the compiled one equals it bitwise on this
    # machine's recorded numbers, tests/test_sac_updates.py)
    for name in ("a", "b"):
        cfg = RLConfig(env="Pendulum-v1", method="sac", steps=1200, envs=2, learning_starts=400, log_interval=200,
                       eval_interval=400, eval_episodes=2, checkpoint_interval=0, seed=4,
                       sac=SACConfig(update="analytic"))
        train_rl(cfg, tmp_path / name, progress=False)
    _same_rows(tmp_path / "a", tmp_path / "b")


def test_novelty_and_skills_fit_same_seed_same_metrics(tmp_path):
    from nbdi.novelty.io import write_labels
    from nbdi.novelty.labels import segment, summarise
    from nbdi.novelty.train import NoveltyFitConfig, fit_novelty
    from nbdi.skills.train import SkillFitConfig, fit_skills

    ds = make_t_junction_dataset(40, seed=2)
    data = save_dataset(ds, tmp_path / "d.h5")
    for name in ("a", "b"):
        fit_novelty(NoveltyFitConfig(data=str(data), steps=150, eval_every=50, state_novelty_steps=50, seed=1),
                    tmp_path / f"novelty_{name}", progress=False)
    _same_rows(tmp_path / "novelty_a", tmp_path / "novelty_b")
    novelty = np.zeros(int(ds.lengths.sum()))
    novelty[ds.starts + 5] = 1.0  # a decision point in every episode
    seg = segment(novelty, ds.starts, ds.lengths, 0.5, 30)
    labels = write_labels(tmp_path / "labels.h5", novelty, ds.starts, ds.lengths, seg,
                          summarise(seg, 0.5, None, 30, "state_action", "threshold"))
    for name in ("a", "b"):
        fit_skills(SkillFitConfig(data=str(data), labels=str(labels), epochs=2, steps_per_epoch=10, seed=3),
                   tmp_path / f"skills_{name}", progress=False)
    _same_rows(tmp_path / "skills_a", tmp_path / "skills_b")


def test_kitchen_collection_independent_of_workers(tmp_path):
    from nbdi.collect.kitchen import KitchenCollectConfig, collect_kitchen

    for workers in (1, 2):
        cfg = KitchenCollectConfig(episodes=2, chunk=1, seed=7, workers=workers, max_tasks=3,
                                   action_noise=(0.05, 0.1), start_posture=0.1)
        collect_kitchen(cfg, tmp_path / f"w{workers}.h5", progress=False)
    with h5py.File(tmp_path / "w1.h5") as a, h5py.File(tmp_path / "w2.h5") as b:
        for key in ("steps/observations", "steps/actions", "steps/executed_actions", "episodes/lengths"):
            np.testing.assert_array_equal(a[key][...], b[key][...])
