"""The method registry (nbdi/methods.py) and what its entries need from the stages: the pipeline
plans each method's labels, skills and run-time novelty, shared stages once; the run-time novelty
of the collector (sac-novelty's intrinsic reward, nbdi-notermdistr's termination); relative
novelty along a sequence."""

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from test_rl import CounterEnv, scripted_executor

from nbdi.methods import METHODS, Method, get_method
from nbdi.rl.collector import EnvBatch, SMDPCollector, TransitionNovelty


def test_registry_entries_name_what_the_stages_compute():
    from nbdi.novelty.labels import MEASURES, SEGMENTATIONS

    for m in METHODS.values():
        assert m.measure in MEASURES and m.segmentation in SEGMENTATIONS, m.name
        assert m.uses_skills == (m.skill_mode in ("nbdi", "spirl")), m.name
        # only nbdi-mode skills have a termination head; spirl-mode ones end at H, or by the novelty module
        if m.uses_skills:
            assert m.termination in (("horizon", "novelty") if m.skill_mode == "spirl" else ("head", "horizon")), \
                m.name
    assert get_method("spirl-fixed-25").skill_length == 25 and get_method("nbdi-p99").percentile == 99.0
    assert get_method("nbdi-notermdistr").uses_novelty_at_run_time and get_method("sac-novelty").intrinsic_novelty
    with pytest.raises(ValueError, match="method x: termination 'head' needs nbdi-mode skills"):
        Method("x", "spirl skills ended by a head they do not have", skill_mode="spirl")
    with pytest.raises(ValueError, match="unknown method 'nbdi-typo'; known: sac, sac-novelty"):
        get_method("nbdi-typo")


def test_pipeline_hands_its_novelty_module_to_skill_fits_that_ask(tmp_path):
    """``skills: {view_convs: novelty}``: every skill fit reads the pipeline's novelty run (SPiRL's
    too, which has no labels), after that stage; without it no skill stage waits for it."""
    from nbdi.experiments.pipeline import PipelineConfig, plan

    stages = {st.name: st for st in plan(PipelineConfig(out=str(tmp_path), methods=["spirl"], seeds=[0],
                                                        skills={"view_convs": "novelty"}))}
    assert "novelty" in stages and "novelty" in stages["skills_spirl_s0"].deps
    assert stages["skills_spirl_s0"].config["view_convs"] == str(tmp_path / "novelty")
    stages = {st.name: st for st in plan(PipelineConfig(out=str(tmp_path), methods=["spirl", "nbdi"], seeds=[0]))}
    assert "view_convs" not in stages["skills_spirl_s0"].config and "novelty" not in stages["skills_spirl_s0"].deps


def test_a_pipeline_seed_reaches_the_skill_fit_and_shares_what_is_upstream(tmp_path):
    """``seed_scope: skills`` (default): 2 seeds are 2 skill fits per model (their configs' seeds
    0 and 1) over one collect, novelty and label stage; seed s's agents (nbdi and its control
    nbdi-fixed alike) run on fit s. ``seed_scope: rl``: one fit that every seed's agents share."""
    from nbdi.experiments.pipeline import PipelineConfig, plan

    stages = {st.name: st for st in plan(PipelineConfig(out=str(tmp_path), methods=["nbdi", "nbdi-fixed", "spirl"],
                                                        seeds=[0, 1]))}
    assert sorted(n for n in stages if not n.startswith("rl_")) == [
        "collect", "label", "novelty", "skills_nbdi_s0", "skills_nbdi_s1", "skills_spirl_s0", "skills_spirl_s1"]
    assert [stages[f"skills_nbdi_s{s}"].config["seed"] for s in (0, 1)] == [0, 1]
    assert stages["skills_nbdi_s0"].deps == stages["skills_nbdi_s1"].deps == ["label"]
    for m in ("nbdi", "nbdi-fixed"):
        for s in (0, 1):
            rl = stages[f"rl_{m}_maze40_v0_s{s}"]
            assert rl.deps == [f"skills_nbdi_s{s}"] and rl.argv[rl.argv.index("--skills") + 1].endswith(
                f"skills_nbdi_s{s}")
    shared = {st.name: st for st in plan(PipelineConfig(out=str(tmp_path), methods=["nbdi"], seeds=[0, 1],
                                                        seed_scope="rl"))}
    assert [n for n in shared if n.startswith("skills")] == ["skills_nbdi"]
    assert "seed" not in shared["skills_nbdi"].config
    assert {tuple(shared[f"rl_nbdi_maze40_v0_s{s}"].deps) for s in (0, 1)} == {("skills_nbdi",)}
    with pytest.raises(ValueError, match="seed_scope"):
        plan(PipelineConfig(out=str(tmp_path), seed_scope="everything"))


def test_pipeline_plans_each_method_and_shares_equal_stages(tmp_path):
    from nbdi.experiments.pipeline import PipelineConfig, plan

    cfg = PipelineConfig(out=str(tmp_path), label_percentile=97.0, seeds=[0],
                         methods=["nbdi", "nbdi-p97", "nbdi-notermdistr", "sac-novelty", "nbdi-p95", "nbdi-state",
                                  "spirl", "spirl-fixed-20", "sac"],
                         rl_methods={"nbdi-p95": {"steps": 1000}})
    stages = {st.name: st for st in plan(cfg)}
    # nbdi, nbdi-p97 (= the pipeline's percentile), notermdistr and sac-novelty share NBDI's labels
    assert sorted(n for n in stages if n.startswith("label")) == ["label", "label_p95", "label_state"]
    # notermdistr: SPiRL's model at H = 30, learnt without termination
    assert sorted(n for n in stages if n.startswith("skills")) == [
        "skills_nbdi_p95_s0", "skills_nbdi_s0", "skills_nbdi_state_s0", "skills_spirl_h20_s0", "skills_spirl_h30_s0",
        "skills_spirl_s0"]
    assert "--measure" in stages["label_state"].argv and stages["label_p95"].argv[
        stages["label_p95"].argv.index("--percentile") + 1] == "95.0"
    assert stages["skills_spirl_h20_s0"].config["max_skill_length"] == 20
    assert "max_skill_length" not in (stages["skills_spirl_s0"].config or {})
    rl = {n.split("_maze")[0][3:]: st for n, st in stages.items() if n.startswith("rl_")}
    argv = rl["nbdi-notermdistr"].argv
    assert argv[argv.index("--skills") + 1].endswith("skills_spirl_h30_s0")
    assert stages["skills_spirl_h30_s0"].config["max_skill_length"] == 30 and "--labels" not in stages[
        "skills_spirl_h30_s0"].argv
    for m in ("nbdi-notermdistr", "sac-novelty"):
        argv = rl[m].argv
        assert argv[argv.index("--labels") + 1].endswith("novelty/labels.h5") and "label" in rl[m].deps
    assert "--skills" not in rl["sac-novelty"].argv and rl["sac"].deps == []
    assert rl["nbdi-p95"].config["steps"] == 1000 and "steps" not in (rl["nbdi"].config or {})
    # a section for a method left out of this run is kept and unused; a name not in the registry is refused
    only_nbdi = plan(PipelineConfig(out=str(tmp_path), methods=["nbdi"], seeds=[0],
                                  rl_methods={"spirl-fixed-30": {"steps": 5}}))
    assert [st.name for st in only_nbdi if st.name.startswith("rl_")] == ["rl_nbdi_maze40_v0_s0"]
    with pytest.raises(ValueError, match="rl_methods names unknown method\\(s\\) \\['spirl-fixed-31x'\\]"):
        plan(PipelineConfig(out=str(tmp_path), methods=["nbdi"], rl_methods={"spirl-fixed-31x": {}}))
    with pytest.raises(ValueError, match="unknown method"):
        plan(PipelineConfig(out=str(tmp_path), methods=["nbdi-typo"]))


def test_relative_novelty_along_a_sequence():
    from nbdi.baselines.relative_novelty import relative_novelty_along

    nov = np.array([1.0, 1.0, 1.0, 4.0, 4.0, 4.0, 1.0])
    out = relative_novelty_along(nov, 2)
    # defined for t = 2..4: mean(nov[t+1:t+3]) / mean(nov[t-2:t])
    assert np.isnan(out[[0, 1, 5, 6]]).all()
    assert out[2:5] == pytest.approx([4.0 / 1.0, 4.0 / 1.0, 2.5 / 2.5])
    assert np.isnan(relative_novelty_along(nov[:4], 2)).all()


def _icm_novelty(state_dim: int = 1):
    """A real (untrained, seeded) ICM as a NoveltyModel: its chi(s, a) is some fixed function."""
    from nbdi.data.preprocess import Normaliser
    from nbdi.novelty.icm import ICM, ICMConfig
    from nbdi.novelty.train import NoveltyModel

    torch.manual_seed(0)
    cfg = ICMConfig(obs="state")
    return NoveltyModel(ICM(cfg, state_dim, 1), Normaliser(np.zeros(state_dim), np.full(state_dim, 3.0)), cfg)


def _run(col, steps):
    out = []
    for _ in range(steps):
        idx = np.flatnonzero(col.need_choice)
        if len(idx):
            col.set_choices(idx, np.zeros((len(idx), 1), np.float32))
        tr = col.step()
        out += [{k: v[i] for k, v in tr.items()} for i in range(len(tr["reward"]))]
    return out


def test_intrinsic_reward_is_the_icms_score_of_the_transition():
    """sac-novelty: each stored reward is the task's plus scale * min(chi / threshold, cap), chi the
    ICM's score of exactly that transition; episode returns stay the task's."""
    model = _icm_novelty()
    s = np.arange(8, dtype=np.float32)[:, None]
    chi = model.score_transitions(s[:-1], np.zeros((7, 1)), s[1:])
    threshold = float(np.median(chi))
    cap = float(np.max(chi / threshold)) * 0.9  # the largest is capped
    nov = TransitionNovelty(model.score_transitions, threshold, intrinsic_scale=0.5, intrinsic_cap=cap)
    col = SMDPCollector(EnvBatch(lambda i: CounterEnv(limit=7), 1, seed=0), scripted_executor([]), horizon=1,
                        gamma=0.9, choice_dim=1, novelty=nov)
    col.reset()
    tr = _run(col, 7)
    task = np.arange(1, 8, dtype=np.float64)  # CounterEnv: reward t + 1
    want = task + 0.5 * np.minimum(chi / threshold, cap)
    assert [float(t["reward"]) for t in tr] == pytest.approx(want.tolist(), rel=1e-5)
    assert (chi / threshold > cap).sum() == 1 and (chi < threshold).any()
    assert col.stats.returns == [pytest.approx(task.sum())]


def test_notermdistr_ends_a_skill_at_the_first_novel_transition():
    """nbdi-notermdistr: the head (here firing at every step) is ignored; a skill ends after the
    first transition scored at or above the threshold, else at H."""
    def score(state, action, next_state, view, next_view):  # the transitions into 3 and 4 are novel
        return np.isin(next_state[:, 0], [3.0, 4.0]).astype(np.float64) * 10.0

    nov = TransitionNovelty(score, threshold=5.0, end_skills=True)
    col = SMDPCollector(EnvBatch(lambda i: CounterEnv(limit=12), 1, seed=0), scripted_executor(np.arange(100.0)),
                        horizon=5, gamma=1.0, choice_dim=1, novelty=nov)
    col.reset()
    tr = _run(col, 12)
    # skills: 0->3 (novel), 3->4 (novel), 4->9 (H = 5), 9->12 (time limit)
    assert [(float(t["state"][0]), int(t["k"])) for t in tr] == [(0.0, 3), (3.0, 1), (4.0, 5), (9.0, 3)]
    assert [bool(t["terminated_by_skill"]) for t in tr] == [True, True, False, False]
    with pytest.raises(ValueError, match="novelty threshold must be a positive finite number"):
        TransitionNovelty(score, threshold=float("nan"))


def test_rl_names_what_a_method_is_missing(tmp_path, capsys):
    from types import SimpleNamespace

    from nbdi.cli import main
    from nbdi.rl.train import check_skills_fit_method

    assert main(["rl", "--env", "Pendulum-v1", "--method", "sac-novelty", "--out", str(tmp_path / "x")]) == 2
    assert "method sac-novelty needs --novelty RUN" in capsys.readouterr().err
    spirl10 = SimpleNamespace(meta={"mode": "spirl"}, horizon=10)
    check_skills_fit_method(spirl10, "RUN", get_method("spirl"))
    with pytest.raises(ValueError, match="skills of length H = 10; method spirl-fixed-20 runs skills of length 20"):
        check_skills_fit_method(spirl10, "RUN", get_method("spirl-fixed-20"))
    with pytest.raises(ValueError, match="a skill model of mode 'spirl'; method nbdi-cumsum needs one trained with "
                       "--mode nbdi"):
        check_skills_fit_method(spirl10, "RUN", get_method("nbdi-cumsum"))


def test_every_label_stage_runs_without_a_config_file_on_one_thread(tmp_path):
    """`nbdi novelty label` takes no --config: with stages side by side (one torch thread each),
    no label stage of any method may get one, and each still runs on one thread (nbdi's own
    --threads), as every torch stage does."""
    from nbdi.experiments.pipeline import PipelineConfig, plan
    from nbdi.experiments.stages import _command

    stages = plan(PipelineConfig(out=str(tmp_path), methods=["nbdi", "nbdi-cumsum", "relative-novelty", "nbdi-p90"],
                                 seeds=[0], skills={"epochs": 2}))
    labels = [st for st in stages if st.name.startswith("label")]
    assert len(labels) == 4
    for st in labels:
        argv = _command(tmp_path, st, threads=1)
        assert "--config" not in argv, st.name
        assert argv[:4] == ["--threads", "1", "novelty", "label"], st.name
    skills = next(st for st in stages if st.name == "skills_nbdi_cumsum_s0")
    argv = _command(tmp_path, skills, threads=1)
    assert "--config" in argv and argv[:2] == ["--threads", "1"]
    assert "threads" not in yaml.safe_load(Path(argv[argv.index("--config") + 1]).read_text())
    assert _command(tmp_path, skills)[:2] == ["skills", "fit"]  # one stage at a time: torch's own threads


def test_an_interrupted_stage_whose_section_changed_starts_again(tmp_path):
    """An interrupted stage continues (--resume) with the section it started with; after an edit of
    its section it cannot continue that checkpoint (another model) and is redone (--overwrite)."""
    import dataclasses

    from nbdi.experiments.pipeline import PipelineConfig, plan
    from nbdi.experiments.stages import _command

    cfg = PipelineConfig(out=str(tmp_path), methods=["nbdi-state"], seeds=[0], skills_nbdi={"epochs": 3})
    st = next(s for s in plan(cfg) if s.name == "skills_nbdi_state_s0")
    assert "--overwrite" in _command(tmp_path, st, threads=1)  # never started
    st.outputs[0].parent.mkdir(parents=True)
    st.outputs[0].write_text("")  # interrupted: outputs, no record
    assert "--resume" in _command(tmp_path, st, threads=1)
    assert "--resume" in _command(tmp_path, st, threads=None)  # only the thread count differs
    edited = dataclasses.replace(st, config={**st.config, "model": {"termination_head": "shared"}})
    assert "--overwrite" in _command(tmp_path, edited, threads=1)


def test_a_finished_stage_whose_section_differs_in_threads_alone_is_reused(tmp_path):
    """The thread count sets how fast a stage runs, not what it computes: a finished stage whose
    section gains ``threads`` is reused, not redone with --overwrite over its finished run."""
    import dataclasses
    import json

    from nbdi.experiments.pipeline import PipelineConfig, plan
    from nbdi.experiments.stages import _record_path, is_done

    cfg = PipelineConfig(out=str(tmp_path), methods=["nbdi-state"], seeds=[0], rl={"steps": 1000})
    st = next(s for s in plan(cfg) if s.name.startswith("rl_nbdi-state"))
    for p in st.outputs:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("")
    rec = _record_path(tmp_path, st)
    rec.parent.mkdir(parents=True, exist_ok=True)
    rec.write_text(json.dumps({"argv": st.argv, "config": st.config}))
    assert is_done(tmp_path, st)
    assert is_done(tmp_path, dataclasses.replace(st, config={**st.config, "threads": 1}))
    assert not is_done(tmp_path, dataclasses.replace(st, config={**st.config, "steps": 2000}))


class ActionLoggingCounter(CounterEnv):
    """CounterEnv that records each (state, action) it is stepped with."""

    def __init__(self, limit):
        super().__init__(limit=limit)
        self.log = []

    def step(self, action):
        self.log.append((float(self.t), float(action[0])))
        return super().step(action)


@pytest.mark.parametrize("backend", ["torch", "auto"])
def test_nbdi_fixed_runs_the_nbdi_decoder_for_h_steps_with_its_head_ignored(backend):
    """The control ``nbdi-fixed``: NBDI's own model, its actions the decoder's on the same z and
    states, every skill H steps long although the head fires at every step (``nbdi`` on the same
    model: one-step skills)."""
    from nbdi.rl.train import method_skill_executor
    from nbdi.skills.model import SkillModel, SkillModelConfig

    torch.manual_seed(0)
    h, limit = 4, 10
    model = SkillModel(SkillModelConfig(latent_dim=2, lstm_hidden=8, decoder_hidden=16, decoder_layers=2,
                                        prior_hidden=16, prior_layers=2, termination_hidden=8,
                                        termination_layers=1, precision="fp32"), 1, 1)
    head = model.termination_net[-1]
    head.weight.data.zero_()
    head.bias.data.fill_(20.0)  # p_end = 1 everywhere
    for name, lengths in (("nbdi", [1] * limit), ("nbdi-fixed", [h, h, limit - 2 * h])):
        envs = EnvBatch(lambda i: ActionLoggingCounter(limit), 1, seed=0)
        col = SMDPCollector(envs, method_skill_executor(model, get_method(name), backend), horizon=h, gamma=1.0,
                            choice_dim=2)
        col.reset()
        ks, chosen = [], []
        rng = np.random.default_rng(1)
        while not col.stats.returns:
            if col.need_choice.any():
                z = rng.normal(size=(1, 2)).astype(np.float32)
                col.set_choices(np.array([0]), z)
                chosen.append((float(col.state[0, 0]), z[0]))
            ks += col.step()["k"].astype(int).tolist()
        assert ks == lengths, name
        # each executed action: the decoder's on the z in force and the state it was taken in
        log = envs.envs[0].log
        starts = [s for s, _ in chosen]
        for state, action in log:
            z = chosen[max(i for i, s in enumerate(starts) if s <= state)][1]
            with torch.no_grad():
                ref, _ = model.decode(torch.from_numpy(z)[None], torch.tensor([[state]], dtype=torch.float32))
            assert action == pytest.approx(float(ref.clamp(-1, 1)), abs=1e-5), (name, state)
