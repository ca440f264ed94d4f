"""`nbdi study`: the registry of studies, and the runner's parts, records, resume and failures."""

import json
from pathlib import Path

import pytest
import yaml

from nbdi.cli import main
from nbdi.experiments import pipeline as pipeline_module
from nbdi.experiments.studies import STUDY_MODULES, all_studies, get_study
from nbdi.experiments.study import Part, Study, StudyContext, StudyFailed, run_study


def test_every_registered_study_has_parts_and_the_list_names_them(capsys):
    studies = all_studies()
    assert len(studies) == len(STUDY_MODULES) >= 5  # one study per module, names unique
    for study in studies.values():
        names = study.part_names()
        assert names and len(set(names)) == len(names) and study.budget and study.question, study.name
    assert main(["study", "--list"]) == 0
    out = capsys.readouterr().out
    for study in studies.values():
        assert f"{study.name} " in out and all(f"  {p} " in out for p in study.part_names())
    assert main(["study", "no-such-study"]) == 2
    assert capsys.readouterr().err.strip() == f"nbdi: error: unknown study 'no-such-study'; known: {', '.join(studies)}"
    assert main(["study", "maze", "--only", "nope"]) == 2
    assert "--only nope: no such part; its parts: results, longer" in capsys.readouterr().err


def _toy(calls: list, fail: str = "") -> Study:
    def part(name):
        def run(ctx: StudyContext):
            calls.append(name)
            if name == fail:
                raise StudyFailed(f"part {name}: broke")
            (ctx.runs / f"{name}.txt").parent.mkdir(parents=True, exist_ok=True)
            (ctx.runs / f"{name}.txt").write_text(name)
            ctx.publish(ctx.runs / f"{name}.txt", f"results/{name}.md")
            return {"made": name}
        return run
    return Study("toy", "does it run?", "a second", tuple(Part(n, f"{n}.md", part(n)) for n in ("a", "b", "c")))


def test_parts_run_in_order_leave_records_and_resume_after_the_last_finished(tmp_path):
    ctx = StudyContext(runs=tmp_path / "runs", docs=tmp_path / "docs", echo=lambda m: None)
    calls = []
    with pytest.raises(StudyFailed, match="part b: broke"):
        run_study(_toy(calls, fail="b"), ctx)
    assert calls == ["a", "b"] and (tmp_path / "docs" / "results" / "a.md").read_text() == "a"
    records = sorted(p.name for p in (tmp_path / "runs" / "studies" / "toy").iterdir())
    assert records == ["a.json"]  # the failed part left none
    assert json.loads((tmp_path / "runs" / "studies" / "toy" / "a.json").read_text())["result"] == {"made": "a"}
    calls.clear()
    summary = run_study(_toy(calls), ctx, resume=True)
    assert calls == ["b", "c"] and summary["done_before"] == ["a"] and set(summary["ran"]) == {"b", "c"}
    calls.clear()
    run_study(_toy(calls), ctx, only=["c", "a"])  # without --resume every chosen part runs, study order
    assert calls == ["a", "c"]
    calls.clear()
    assert run_study(_toy(calls), ctx, skip=["a"], dry_run=True) == {"study": "toy", "to_run": ["b", "c"],
                                                                     "done_before": []}
    assert calls == []
    with pytest.raises(ValueError, match="--skip d: no such part; its parts: a, b, c"):
        run_study(_toy(calls), ctx, skip=["d"])


def test_a_part_publishes_only_what_was_made_and_runs_nbdi_commands(tmp_path):
    ctx = StudyContext(runs=tmp_path / "runs", docs=tmp_path / "docs", echo=lambda m: None, part="p")
    with pytest.raises(StudyFailed, match="part p: .*missing.md was not made"):
        ctx.publish(tmp_path / "missing.md", "results/x.md")
    assert not (tmp_path / "docs" / "results" / "x.md").exists()
    report = tmp_path / "report"  # an `nbdi report` folder without skill lengths (flat methods only)
    report.mkdir()
    for name in ("results.md", "results.json", "curves_maze40-v0_success.png"):
        (report / name).write_text(name)
    ctx.publish_report(report, "results/maze", curves_prefix="longer_")
    assert sorted(p.name for p in (tmp_path / "docs" / "results").iterdir()) == [
        "longer_curves_maze40-v0_success.png", "maze_results.json", "maze_results.md"]
    data = tmp_path / "d.h5"
    made = ctx.nbdi("data", "synthetic", "--out", data, "--episodes", 3, threads=None)
    assert data.exists() and made is None  # a command that prints no JSON summary
    summary = ctx.nbdi("data", "inspect", data, "--json", threads=None)
    assert summary["episodes"] == 3
    with pytest.raises(StudyFailed, match=r"part p: `nbdi data inspect .*nothing.h5` exited 2 \(its log: "):
        ctx.nbdi("data", "inspect", tmp_path / "nothing.h5", threads=None, log=tmp_path / "log.txt")
    assert "nothing.h5" in (tmp_path / "log.txt").read_text()


def test_a_pipeline_part_runs_its_config_under_the_studys_runs_folder(tmp_path, monkeypatch):
    configs = tmp_path / "configs"
    configs.mkdir()
    (configs / "p.yaml").write_text(yaml.safe_dump({"out": "runs/p_results", "envs": ["Pendulum-v1"],
                                                    "methods": ["sac"]}))
    seen = {}

    def fake_run(cfg, echo, only):
        seen.update(out=cfg.out, seeds=cfg.seeds, only=only, methods=cfg.methods)
        return {"ran": {}}

    monkeypatch.setattr(pipeline_module, "run_pipeline", fake_run)
    ctx = StudyContext(runs=tmp_path / "elsewhere", docs=tmp_path / "docs", configs=configs, echo=lambda m: None,
                       overrides=["methods=[sac,spirl]"])
    ctx.pipeline("p.yaml", "seeds=[4]", only=("rl_*",))
    assert seen == {"out": str(tmp_path / "elsewhere" / "p_results"), "seeds": [4], "only": ["rl_*"],
                    "methods": ["sac", "spirl"]}
    monkeypatch.setattr(pipeline_module, "run_pipeline", lambda cfg, echo, only: {"failed": ["rl_sac_x"]})
    with pytest.raises(StudyFailed, match="pipeline p.yaml: stages failed: rl_sac_x"):
        ctx.pipeline("p.yaml")


def test_the_maze_figures_study_regenerates_the_committed_pictures(tmp_path):
    """The study's `downstream` part remakes docs/figures/maze30.png byte for byte."""
    study = get_study("maze-figures")
    ctx = StudyContext(runs=tmp_path / "runs", docs=tmp_path / "docs", echo=lambda m: None)
    run_study(study, ctx, only=["downstream"])
    repo = Path(__file__).resolve().parents[1]
    for name in ("maze30.png", "maze40.png"):
        assert (tmp_path / "docs" / "figures" / name).read_bytes() == (repo / "docs" / "figures" / name).read_bytes()


def test_a_baselines_page_is_remade_from_its_record_alone(tmp_path):
    """`nbdi study baselines --only sweeps-page` where the run folders are gone: the committed page
    again, line for line (but the line naming where it read its runs)."""
    repo = Path(__file__).resolve().parents[1]
    docs = tmp_path / "docs"
    pages, committed_pages = docs / "results" / "baselines", repo / "docs" / "results" / "baselines"
    pages.mkdir(parents=True)
    record = "baselines_maze40_sweeps_runs.json"
    (pages / record).write_bytes((committed_pages / record).read_bytes())
    ctx = StudyContext(runs=tmp_path / "runs", docs=docs, echo=lambda m: None)
    run_study(get_study("baselines"), ctx, only=["sweeps-page"])
    made = (pages / "baselines_maze40_sweeps.md").read_text().splitlines()
    committed = (committed_pages / "baselines_maze40_sweeps.md").read_text().splitlines()
    assert len(made) == len(committed) > 20
    assert [a for a, b in zip(made, committed) if a != b and not a.startswith("Generated by")] == []
    assert (pages / "baselines_maze40_threshold_eval_success.png").stat().st_size > 10_000
    assert (pages / record).read_bytes() == (committed_pages / record).read_bytes()


def test_every_study_module_imports_and_the_readings_take_their_arguments():
    """Every module of the studies package imports (its readings are also commands: `python -m ...`)."""
    import importlib
    import pkgutil

    import nbdi.experiments.studies as studies

    names = [m.name for m in pkgutil.walk_packages(studies.__path__, "nbdi.experiments.studies.")]
    assert {"nbdi.experiments.studies.kitchen.closed_loop", "nbdi.experiments.studies.baselines.page",
            "nbdi.experiments.studies.stacking_closed_loop"} <= set(names)
    for name in names:
        importlib.import_module(name)
    from nbdi.experiments.studies.kitchen import closed_loop

    with pytest.raises(SystemExit) as stop:
        closed_loop.main(["--help"])
    assert stop.value.code == 0


def test_the_kitchen_diagnostics_read_each_runs_metrics(tmp_path):
    from nbdi.experiments.studies.kitchen import diagnostics
    from nbdi.experiments.study import printed

    run = tmp_path / "rl" / "nbdi_kitchenmkbl_v0_s0"
    run.mkdir(parents=True)
    (run / "metrics.csv").write_text(
        "env_steps,updates,eval_return,eval_sample_return,return,divergence,skill_len_mean\n"
        "10000,100,0.5,0.25,1.0,3.0,4.0\n20000,200,0.25,0.75,2.0,5.0,8.0\n")
    rows = printed(diagnostics.main, [str(tmp_path / "rl")]).strip().splitlines()
    assert rows[-1] == "| nbdi_kitchenmkbl_v0_s0 | 20000 | 200 | 0.50 / 0.25 | 0.75 / 0.75 | 1.50 | 5.0 | 4.0 / 8.0 |"
