"""The termination head's phase and study (nbdi/skills/termination.py, nbdi/analysis/termination_heads.py):
what the head is trained to say at each row, a classifier that learns a rare class, the
standardisation folded into its first layer, and the phase in a real fit."""

import numpy as np
import pytest
import torch

from nbdi.analysis.termination_heads import HeadLoss, best_threshold, probabilities, scores, train_classifier
from nbdi.skills.data import nbdi_segments
from nbdi.skills.termination import head_targets, train_head


def test_head_targets_are_the_segments_betas_row_by_row():
    """Every segment's beta = 1 sits on a row whose next row is a decision point; the only rows with
    that target and beta = 0 are the last steps of segments that H cut at the same row."""
    rng = np.random.default_rng(0)
    lengths = np.array([40, 7, 60, 1, 33])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    dp = rng.random(lengths.sum()) < 0.08
    target = head_targets(dp, starts, lengths)
    assert not target[starts + lengths - 1].any()
    h = 6
    rows, k, ended = nbdi_segments(dp, starts, lengths, h)
    for r, n, e in zip(rows, k, ended):
        for j in range(n):
            beta = e and j == n - 1
            if beta:
                assert target[r + j], (r, j)
            elif target[r + j]:
                assert j == n - 1 == h - 1, (r, j)  # H ended the segment where the next row is a decision point
    assert target.sum() == (dp[1:] & ~np.isin(np.arange(1, len(dp)), starts)).sum()


def test_a_weighted_head_finds_a_rare_class_that_plain_bce_leaves_below_one_half():
    """2 % positives where x0 > 2.05 plus label noise: with balanced weights the head fires on the
    positives at p > 0.5; plain BCE learns probabilities mostly under 0.5, and the threshold tuned on
    the training rows recovers most of the F1."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(20000, 3)).astype(np.float32)
    y = (x[:, 0] + 0.3 * rng.normal(size=len(x)) > 2.05)
    assert 0.01 < y.mean() < 0.04
    xv = rng.normal(size=(20000, 3)).astype(np.float32)
    yv = (xv[:, 0] + 0.3 * rng.normal(size=len(xv)) > 2.05)
    f1 = {}
    for loss in (HeadLoss("bce"), HeadLoss("balanced", "balanced")):
        net = train_classifier(x, y, loss, steps=600, hidden=32, layers=2)
        p_tr, p_va = probabilities(net, x), probabilities(net, xv)
        f1[loss.name] = (scores(p_va, yv, 0.5), scores(p_va, yv, best_threshold(p_tr, y)))
    assert f1["balanced"][0]["recall"] > 0.9 > f1["bce"][0]["recall"]
    assert f1["bce"][1]["f1"] > 0.6 and f1["balanced"][1]["f1"] > 0.6
    assert f1["bce"][1]["f1"] == pytest.approx(f1["balanced"][1]["f1"], abs=0.1)


def test_the_folded_standardisation_reads_raw_inputs_as_the_trained_net_read_standardised_ones():
    """Inputs on wildly different scales (1e3 and 1e-3): the head trains on standardised inputs and
    returns an MLP on the raw ones that separates them as well."""
    rng = np.random.default_rng(1)
    x = np.stack([rng.normal(0, 1e3, 4000), rng.normal(5, 1e-3, 4000)], 1).astype(np.float32)
    y = (x[:, 0] / 1e3 + (x[:, 1] - 5) / 1e-3) > 1.5
    net = train_head(x, y, hidden=16, layers=2, steps=400, pos_weight=4.0)
    f1 = scores(probabilities(net, x), y, 0.5)["f1"]
    raw = train_head(x, y, hidden=16, layers=2, steps=400, pos_weight=4.0, standardise=False)
    assert f1 > 0.85 > scores(probabilities(raw, x), y, 0.5)["f1"]


def test_the_head_phase_of_a_fit_learns_the_switches_its_short_fit_missed(tmp_path):
    """A fit too short for its head to learn the switches (held-out F1 low after 2 x 10 steps): the
    head phase on the frozen model finds them, the summary and best.pt carry the new head, the
    decoder is untouched, and a resume of the finished fit does not run the phase again."""
    from test_skills import primitives_dataset

    from nbdi.data import save_dataset
    from nbdi.novelty.io import write_labels
    from nbdi.novelty.labels import segment, summarise
    from nbdi.runs import read_metrics
    from nbdi.skills.train import LoadedSkills, SkillFitConfig, fit_skills

    ds, dp = primitives_dataset(200)
    data = save_dataset(ds, tmp_path / "prim.h5")
    seg = segment(dp.astype(float), ds.starts, ds.lengths, 0.5, 30)
    labels = write_labels(tmp_path / "labels.h5", dp.astype(float), ds.starts, ds.lengths, seg,
                          summarise(seg, 0.5, None, 30, "state_action", "threshold"))
    common = dict(data=str(data), labels=str(labels), epochs=2, steps_per_epoch=10, seed=1)
    s0 = fit_skills(SkillFitConfig(**common, termination_steps=0), tmp_path / "without", progress=False)
    s1 = fit_skills(SkillFitConfig(**common), tmp_path / "with", progress=False)
    phase = s1["termination_phase"]
    assert s0["val_termination_f1"] < 0.5 and "termination_phase" not in s0
    assert phase["f1_before"] == pytest.approx(s0["val_termination_f1"])
    assert s1["val_termination_f1"] == phase["f1_after"] > 0.8
    a, b = LoadedSkills.load(tmp_path / "without").model, LoadedSkills.load(tmp_path / "with").model
    for name, p in a.named_parameters():
        assert torch.equal(p, dict(b.named_parameters())[name]) != name.startswith("termination_net"), name
    rows = read_metrics(tmp_path / "with")
    again = fit_skills(SkillFitConfig(**common), tmp_path / "with", resume=True, progress=False)
    assert again["termination_phase"] == phase and read_metrics(tmp_path / "with") == rows
