"""The state-action novelty module: known answers on synthetic data, labelling rules, commands."""

import json

import numpy as np
import pytest

from nbdi.cli import main
from nbdi.data import TrajectoryDataset, load_dataset, save_dataset
from nbdi.data.synthetic import make_t_junction_dataset
from nbdi.novelty.labels import cumsum_threshold_from_percentile, segment, segment_episode, summarise
from nbdi.novelty.train import NoveltyFitConfig, NoveltyModel, fit_novelty


@pytest.fixture(scope="module")
def t_junction(tmp_path_factory):
    root = tmp_path_factory.mktemp("tj")
    data = save_dataset(make_t_junction_dataset(200, seed=0), root / "tj.h5")
    cfg = NoveltyFitConfig(data=str(data), steps=3000, state_novelty_steps=600, seed=0)
    fit_novelty(cfg, root / "run", progress=False)
    return data, root / "run"


def test_novelty_peaks_at_the_t_junction(t_junction):
    data, run = t_junction
    ds = load_dataset(data)
    chi = NoveltyModel.load(run).score(ds)
    step = np.arange(ds.num_transitions) - ds.starts[ds.episode_ids()]
    junction = np.array([m["junction_step"] for m in ds.metadata])[ds.episode_ids()]
    top = chi >= np.nanpercentile(chi, 97)
    near = np.abs(step - junction) <= 4
    assert near[top].mean() >= 0.8  # the top 3 % sit in the junction region
    # and the region is far more novel on average than the corridor before it
    corridor = (step >= 3) & (step <= junction - 6)
    assert np.nanmean(chi[near]) > 5 * np.nanmean(chi[corridor])
    assert np.isnan(chi[ds.starts + ds.lengths - 1]).all()  # no successor, no score


def _rotations_dataset(rare_p=0.05, episodes=120, length=60, seed=0):
    """Two angles; the frequent action turns angle 1, the rare one angle 2, each by an amount
    that depends nonlinearly on the other angle. Observations are (cos, sin) of both."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(episodes):
        th = rng.uniform(-np.pi, np.pi, 2)
        obs, acts, rare = [], [], []
        for _ in range(length):
            obs.append(np.r_[np.cos(th), np.sin(th)])
            r = rng.random() < rare_p
            a = np.array([0.0, 1.0]) if r else np.array([1.0, 0.0])
            th = th + 0.3 * a * (1.0 + 0.8 * np.sin(2 * th[::-1]))
            acts.append(a)
            rare.append(r)
        eps.append({"observations": np.asarray(obs, np.float32), "actions": np.asarray(acts, np.float32),
                    "rare": np.asarray(rare)})
    return TrajectoryDataset.from_episodes(eps)


def test_rarer_transitions_score_higher(tmp_path):
    ds = _rotations_dataset()
    path = save_dataset(ds, tmp_path / "rot.h5")
    fit_novelty(NoveltyFitConfig(data=str(path), steps=2500, state_novelty_steps=0), tmp_path / "run", progress=False)
    chi = NoveltyModel.load(tmp_path / "run").score(load_dataset(path))
    rare = ds["rare"].astype(bool)
    ok = np.isfinite(chi)
    assert np.mean(chi[rare & ok]) > 2 * np.mean(chi[~rare & ok])


def test_state_and_conditional_action_measures(t_junction):
    data, run = t_junction
    ds = load_dataset(data)
    model = NoveltyModel.load(run)
    sa, s, ca = (model.score(ds, m) for m in ("state_action", "state", "conditional_action"))
    ok = np.isfinite(sa)
    np.testing.assert_allclose(ca[ok], sa[ok] / s[ok], rtol=1e-5)
    assert (s[ok] > 0).all()
    # chi(s) regresses chi(s,a) from the state: the two rank transitions alike
    from nbdi.experiments.grid_study import spearman

    assert spearman(sa[ok], s[ok]) > 0.5


# ------------------------------------------------------------------ labelling rules
def test_threshold_segmentation_by_hand():
    nov = np.array([0, 0, 5, 0, 0, 0, 5, 0, 0, 0.0])  # decision points at 2 and 6
    starts, lengths, beta, dp, by_rule = segment_episode(nov, threshold=1.0, max_skill_length=30)
    assert starts.tolist() == [0, 2, 6] and lengths.tolist() == [2, 4, 4]
    assert beta.tolist() == [0, 1, 0, 0, 0, 1, 0, 0, 0, 0]  # last step before each decision point
    assert by_rule.tolist() == [True, True, False]  # the last skill is cut by the episode end
    assert dp.tolist() == [False, False, True, False, False, False, True, False, False, False]


def test_h_cap_carries_no_label():
    nov = np.array([0, 0, 5, 0, 0, 0, 5, 0, 0, 0.0])
    starts, lengths, beta, _, by_rule = segment_episode(nov, 1.0, max_skill_length=3)
    assert starts.tolist() == [0, 2, 5, 6, 9] and lengths.tolist() == [2, 3, 1, 3, 1]
    assert beta.tolist() == [0, 1, 0, 0, 0, 1, 0, 0, 0, 0]  # the capped skills (2-4, 6-8) have none
    # a decision point exactly H steps after the start: the skill has length H, no label
    nov = np.zeros(8)
    nov[3] = 9
    starts, lengths, beta, _, _ = segment_episode(nov, 1.0, max_skill_length=3)
    assert lengths.tolist() == [3, 3, 2] and beta.sum() == 0


def test_episode_boundaries_and_nan():
    nov = np.array([0, 9, 0, 0, 9, 0, np.nan])
    seg = segment(np.concatenate([nov, nov]), np.array([0, 7]), np.array([7, 7]), 1.0, 30)
    for e in range(2):  # each episode segmented on its own, the first skill starting at 0
        assert seg.skill_starts[e].tolist() == [0, 1, 4]
        assert seg.terminations[e].tolist() == [1, 0, 0, 1, 0, 0, 0]
    assert not seg.decision_points[0][6]  # NaN is never a decision point
    s = summarise(seg, 1.0, None, 30, "state_action", "threshold")
    assert s["decision_point_fraction"] == pytest.approx(4 / 14)
    assert s["skills"] == 6 and s["skills_shorter_than_H"] == 1.0
    assert s["skill_length_bins"]["1-10"] == 1.0


def test_cumsum_segmentation():
    starts, lengths, beta, _, _ = segment_episode(np.ones(7), 2.5, 30, "cumsum")
    assert starts.tolist() == [0, 3, 6] and lengths.tolist() == [3, 3, 1]
    assert beta.tolist() == [0, 0, 1, 0, 0, 1, 0]
    starts, lengths, beta, _, _ = segment_episode(np.ones(7), 100.0, 4, "cumsum")
    assert lengths.tolist() == [4, 3] and beta.sum() == 0  # capped at H, no labels
    # a percentile means the sum at which the rule cuts as many skills as the threshold rule: here
    # the threshold rule (threshold 1) makes 4 skills, cumsum makes 9 at sums <= 0 and 3 in (0, 1]
    nov = np.array([0, 0, 1, 0, 0, 1, 0, 0, 1], float)
    thr = cumsum_threshold_from_percentile(nov, np.array([0]), np.array([9]), 90, 30)
    assert 0.0 < thr <= 1.0
    assert segment_episode(nov, thr, 30, "cumsum")[1].tolist() == [3, 3, 3]


def test_cumsum_threshold_matches_the_threshold_rules_skill_count():
    rng = np.random.default_rng(0)
    nov = rng.lognormal(-3.0, 1.0, size=20 * 200)
    starts, lengths = np.arange(20) * 200, np.full(20, 200)
    n_threshold = sum(len(s) for s in segment(nov, starts, lengths, np.percentile(nov, 97), 30).skill_starts)
    thr = cumsum_threshold_from_percentile(nov, starts, lengths, 97, 30)
    n_cumsum = sum(len(s) for s in segment(nov, starts, lengths, thr, 30, "cumsum").skill_starts)
    assert abs(n_cumsum - n_threshold) <= 0.02 * n_threshold
    assert n_threshold > 20 * 200 / 30 * 1.2  # the rule ends skills early: the match is not trivial (all at H)


# ------------------------------------------------------------------ training mechanics and commands
def test_resume_continues_exactly(tmp_path):
    data = save_dataset(make_t_junction_dataset(30, seed=1), tmp_path / "d.h5")
    base = dict(data=str(data), eval_every=50, state_novelty_steps=0, patience=100)
    fit_novelty(NoveltyFitConfig(steps=200, **base), tmp_path / "full", progress=False)
    fit_novelty(NoveltyFitConfig(steps=100, **base), tmp_path / "part", progress=False)
    fit_novelty(NoveltyFitConfig(steps=200, **base), tmp_path / "part", resume=True, progress=False)
    from nbdi.runs import read_metrics

    full, part = read_metrics(tmp_path / "full"), read_metrics(tmp_path / "part")
    assert [r["step"] for r in part] == ["50", "100", "150", "200"]
    for a, b in zip(full, part):
        assert a["train_loss"] == b["train_loss"] and a["val_loss"] == b["val_loss"]


def test_commands_on_t_junction(t_junction, tmp_path, capsys):
    data, run = t_junction
    assert main(["novelty", "score", "--model", str(run), "--data", str(data), "--out", str(tmp_path / "s.h5"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scored"] == 200 * 31
    assert main(["novelty", "label", "--model", str(run), "--data", str(data), "--percentile", "97",
                 "--out", str(tmp_path / "l.h5"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    for k in ("threshold", "percentile", "decision_point_fraction", "skills_shorter_than_H", "skill_length_bins"):
        assert k in s
    assert abs(s["decision_point_fraction"] - 0.03) < 0.005  # the labelled fraction matches the percentile
    assert set(s["skill_length_bins"]) == {"1-10", "11-20", "21-30"}
    from nbdi.novelty.io import read_labels

    labels = read_labels(tmp_path / "l.h5")
    labels.check_matches(load_dataset(data))
    assert labels.termination.sum() > 0 and len(labels.novelty) == 200 * 32
    assert main(["novelty", "label", "--model", str(run), "--data", str(data), "--threshold", "1e9",
                 "--out", str(tmp_path / "l2.h5"), "--json", "--segmentation", "cumsum"]) == 0
    assert json.loads(capsys.readouterr().out)["decision_point_fraction"] == 0.0
    assert main(["novelty", "show", "--model", str(run), "--data", str(data), "--out", str(tmp_path / "show")]) == 0
    assert (tmp_path / "show" / "extremes.png").exists() and (tmp_path / "show" / "positions.png").exists()


def test_clear_errors(t_junction, tmp_path, capsys):
    data, run = t_junction
    assert main(["novelty", "score", "--model", str(tmp_path), "--data", str(data)]) == 2
    assert "no trained novelty model" in capsys.readouterr().err
    other = save_dataset(TrajectoryDataset.from_episodes([{"observations": np.zeros((5, 3), np.float32),
                                                          "actions": np.zeros((5, 2), np.float32)}]),
                         tmp_path / "o.h5")
    assert main(["novelty", "score", "--model", str(run), "--data", str(other)]) == 2
    assert "observations have 3 dims, the model was trained on 6" in capsys.readouterr().err


def test_image_icm_trains_on_views(tmp_path):
    data = save_dataset(make_t_junction_dataset(12, seed=2, images=True), tmp_path / "img.h5")
    summary = fit_novelty(NoveltyFitConfig(data=str(data), steps=60, eval_every=30, state_novelty_steps=20),
                          tmp_path / "run", progress=False)
    assert summary["obs"] == "both"
    from nbdi.runs import read_metrics

    rows = [r for r in read_metrics(tmp_path / "run") if r["phase"] == "icm"]
    assert float(rows[-1]["train_loss"]) < float(rows[0]["train_loss"]) * 1.5
    chi = NoveltyModel.load(tmp_path / "run").score(load_dataset(data))
    assert np.isfinite(chi).sum() == 12 * 31


def test_label_decision_points_follows_its_config():
    """The library's labelling (what `nbdi novelty label` calls): the percentile threshold is the
    data's percentile, an absolute threshold replaces it, H caps the skills; bad values fail."""
    import numpy as np

    from nbdi.novelty.labels import LabelConfig, label_decision_points

    novelty = np.array([0.1, 0.2, 5.0, 0.1, 0.3, 0.2, 4.0, 0.1, 0.2, np.nan])
    starts, lengths = np.array([0]), np.array([10])
    seg, summary = label_decision_points(novelty, starts, lengths, LabelConfig(percentile=80.0))
    assert summary["threshold"] == pytest.approx(float(np.nanpercentile(novelty, 80.0)))
    assert summary["percentile"] == 80.0 and summary["max_skill_length"] == 30
    assert seg.decision_points[0].nonzero()[0].tolist() == [2, 6]
    assert seg.skill_starts[0].tolist() == [0, 2, 6]  # a skill ends just before each decision point
    seg, summary = label_decision_points(novelty, starts, lengths, LabelConfig(threshold=4.5, max_skill_length=3))
    assert summary["percentile"] is None and seg.decision_points[0].nonzero()[0].tolist() == [2]
    assert seg.skill_lengths[0].tolist() == [2, 3, 3, 2]
    for bad in ({"segmentation": "median"}, {"max_skill_length": 0}, {"percentile": 120.0}):
        with pytest.raises(ValueError):
            LabelConfig(**bad)


def test_label_and_score_files_validated_before_publish(tmp_path):
    """A labels / scores file whose rows do not match its episode index is never published: the
    error names the destination and a file already there is left as it was."""
    from nbdi.data import DatasetError
    from nbdi.novelty.io import read_labels, read_scores, write_labels, write_scores

    nov = np.array([0, 9, 0, 0, 9, 0, np.nan])
    starts, lengths = np.array([0, 7]), np.array([7, 7])
    seg = segment(np.concatenate([nov, nov]), starts, lengths, 1.0, 30)
    summary = summarise(seg, 1.0, None, 30, "state_action", "threshold")
    good = write_labels(tmp_path / "labels.h5", np.concatenate([nov, nov]), starts, lengths, seg, summary)
    before = good.read_bytes()
    with pytest.raises(DatasetError, match=r"labels\.h5.*steps/novelty has 13 rows, the episode index 14 steps"):
        write_labels(good, np.concatenate([nov, nov])[:13], starts, lengths, seg, summary)
    with pytest.raises(DatasetError, match="the episode index is not contiguous"):
        write_labels(good, np.concatenate([nov, nov]), np.array([0, 6]), lengths, seg, summary)
    assert good.read_bytes() == before and read_labels(good).skill_length.tolist() == [1, 3, 3, 1, 3, 3]
    write_scores(tmp_path / "scores.h5", np.zeros(14), starts, lengths, {})
    with pytest.raises(DatasetError, match=r"scores\.h5.*steps/novelty has 15 rows"):
        write_scores(tmp_path / "scores.h5", np.zeros(15), starts, lengths, {})
    assert len(read_scores(tmp_path / "scores.h5")[0]) == 14
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.h5", "scores.h5"]  # no temporary left


def test_relative_state_and_run_time_scores_match_the_offline_ones(t_junction, tmp_path, capsys):
    """relative_state is the relative novelty of chi(s) along each episode; score_transitions on
    raw observations (what `nbdi rl` scores while acting) is the offline chi(s, a) of those rows."""
    from nbdi.baselines.relative_novelty import relative_novelty_along

    data, run = t_junction
    ds, model = load_dataset(data), NoveltyModel.load(run)
    chi_s, rel = model.score(ds, "state"), model.score(ds, "relative_state", relative_lag=3)
    for e in (0, 7):
        s0, n = int(ds.starts[e]), int(ds.lengths[e])
        assert np.allclose(rel[s0:s0 + n], relative_novelty_along(chi_s[s0:s0 + n], 3), equal_nan=True)
    # full windows of 3 on each side, inside the steps chi(s) scores (not the last: it has no successor)
    assert np.isfinite(rel).sum() == sum(max(0, n - 7) for n in ds.lengths.tolist())
    chi = model.score(ds)
    obs, act = np.asarray(ds["observations"][...]), np.asarray(ds["actions"][...])
    rows = np.arange(int(ds.starts[3]), int(ds.starts[3] + ds.lengths[3]) - 1)
    assert np.allclose(model.score_transitions(obs[rows], act[rows], obs[rows + 1]), chi[rows], rtol=1e-5)
    assert main(["novelty", "label", "--model", str(run), "--data", str(data), "--measure", "relative_state",
                 "--out", str(tmp_path / "rel.h5"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    # the 97th percentile of the defined scores (full windows of 10: 32 - 21 steps per episode)
    assert s["measure"] == "relative_state" and 0.02 < s["decision_points"] / (200 * 11) < 0.04
