"""The termination-head study's pieces (nbdi/analysis/termination_heads.py): what the head is
trained to say at each row, and a classifier that learns a rare class."""

import numpy as np
import pytest

from nbdi.analysis.termination_heads import (
    HeadLoss,
    best_threshold,
    head_targets,
    probabilities,
    scores,
    train_classifier,
)
from nbdi.skills.data import nbdi_segments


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
