"""The baselines pages' record (nbdi.experiments.studies.baselines.page): the runs of a page keep the
upstream fits they were made on, and
a rerun of an upstream stage (another machine type) neither rewrites the recorded runs' tables nor
hides which runs were made on the new fit."""

import pytest

from nbdi.config import to_dict
from nbdi.experiments.pipeline import PipelineConfig
from nbdi.experiments.studies.baselines import page


@pytest.fixture(scope="module")
def baselines():
    return page


def _run(method, seed, steps=100000):
    cfg = {"method": method, "env": "nbdi/Maze40-v0", "seed": seed, "steps": steps, "eval_interval": 20000}
    return {"cfg": cfg, "rows": [{"env_steps": float(steps), "eval_success": 0.0}]}


def _upstream(threshold, loss, overlap_threshold=None):
    cfg = PipelineConfig(methods=["nbdi-notermdistr"], seed_scope="rl")
    up = {"pipeline": to_dict(cfg), "labels": {"labels.json": {"threshold": threshold}},
          "skills": {"skills_spirl_h30": {"best_val_loss": loss}}}
    if overlap_threshold is not None:
        up["label_overlap"] = {"window": 2, "thresholds": {"labels.json": overlap_threshold}, "rows": []}
    return up


def test_notermdistr_runs_on_nbdi_labels_and_spirl_h30(baselines):
    # NoTermDistr: SPiRL's H = 30 skills, ended by the novelty module at NBDI's labels' threshold
    stages = baselines.run_stages("nbdi-notermdistr", PipelineConfig(seed_scope="rl"))
    assert stages == {"labels": ["labels.json"], "skills": ["skills_spirl_h30"]}
    # one skill fit per seed: seed 2's run is made on seed 2's fit
    assert baselines.run_stages("nbdi-notermdistr", PipelineConfig(), 2)["skills"] == ["skills_spirl_h30_s2"]
    assert baselines.run_stages("sac", PipelineConfig()) == {"labels": [], "skills": []}


def test_a_refit_stage_keeps_the_recorded_fit_while_a_recorded_run_was_made_on_it(baselines):
    old = {**_upstream(0.131, 0.268), "runs": {"nbdi-notermdistr_maze40_v0_s0": _run("nbdi-notermdistr", 0)}}
    # seed 0 recorded before runs kept their fits (no "upstream"); seed 1 rerun on a refit of both stages
    merged = baselines.merge_record(old, {"nbdi-notermdistr_maze40_v0_s1": _run("nbdi-notermdistr", 1)},
                                    _upstream(0.138, 0.264, overlap_threshold=0.138))
    runs = merged["runs"]
    assert runs["nbdi-notermdistr_maze40_v0_s0"]["upstream"] == {"labels": {"labels.json": 0.131},
                                                                 "skills": {"skills_spirl_h30": 0.268}}
    assert runs["nbdi-notermdistr_maze40_v0_s1"]["upstream"] == {"labels": {"labels.json": 0.138},
                                                                 "skills": {"skills_spirl_h30": 0.264}}
    assert merged["labels"]["labels.json"]["threshold"] == 0.131
    assert merged["skills"]["skills_spirl_h30"]["best_val_loss"] == 0.268
    assert "label_overlap" not in merged  # the folder's overlap is of labels the tables do not hold
    lines = baselines.other_fits(merged)
    assert len(lines) == 2
    assert lines[0].startswith("`labels.json` at threshold 0.138 (the tables' 0.131)")
    assert lines[1].startswith("`skills_spirl_h30` at held-out loss 0.264 (the tables' 0.268)")
    assert all(line.endswith("NBDI-NoTermDistr seed 1") for line in lines)


def test_a_refit_stage_replaces_the_recorded_fit_once_no_recorded_run_is_made_on_it(baselines):
    old = {**_upstream(0.131, 0.268), "runs": {"nbdi-notermdistr_maze40_v0_s0": _run("nbdi-notermdistr", 0)}}
    merged = baselines.merge_record(old, {"nbdi-notermdistr_maze40_v0_s0": _run("nbdi-notermdistr", 0)},
                                    _upstream(0.138, 0.264, overlap_threshold=0.138))
    assert merged["labels"]["labels.json"]["threshold"] == 0.138
    assert merged["skills"]["skills_spirl_h30"]["best_val_loss"] == 0.264
    assert merged["label_overlap"]["thresholds"] == {"labels.json": 0.138}
    assert baselines.other_fits(merged) == []


def test_a_shorter_rerun_does_not_replace_a_finished_run(baselines):
    old = {**_upstream(0.131, 0.268), "runs": {"nbdi-notermdistr_maze40_v0_s0": _run("nbdi-notermdistr", 0)}}
    partial = _run("nbdi-notermdistr", 0, steps=100000)
    partial["rows"] = [{"env_steps": 40000.0, "eval_success": 0.5}]
    merged = baselines.merge_record(old, {"nbdi-notermdistr_maze40_v0_s0": partial}, _upstream(0.138, 0.264))
    assert merged["runs"]["nbdi-notermdistr_maze40_v0_s0"]["rows"][-1]["env_steps"] == 100000.0
    assert merged["labels"]["labels.json"]["threshold"] == 0.131
