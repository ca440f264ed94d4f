"""Part of a plan: `nbdi pipeline --only STAGE` / `--skip STAGE` (nbdi.experiments.stages.select_stages)."""

from pathlib import Path

import pytest
import yaml

from nbdi.cli import main
from nbdi.experiments.pipeline import run_pipeline
from nbdi.experiments.stages import Stage, select_stages

from conftest import tiny_pipeline


def _chain(*names_deps: tuple[str, list[str]]) -> list[Stage]:
    return [Stage(n, ["rl"], None, [Path(n)], deps, True, True) for n, deps in names_deps]


def test_only_brings_the_upstream_stages_not_done_and_skip_what_reads_a_skipped_one():
    stages = _chain(("a", []), ("b", ["a"]), ("c", ["b"]), ("d", ["a"]))
    kept, out = select_stages(stages, set(), only=["c"])
    assert [s.name for s in kept] == ["a", "b", "c"] and out == {"d": "not asked for (--only)"}
    kept, _ = select_stages(stages, {"a", "b"}, only=["c"])  # reused stages stay, they run nothing
    assert [s.name for s in kept] == ["a", "b", "c"]
    kept, out = select_stages(stages, set(), skip=["b"])
    assert [s.name for s in kept] == ["a", "d"] and out == {"b": "skipped (--skip)", "c": "reads a stage left out"}
    kept, out = select_stages(stages, {"a", "b"}, skip=["b"])  # a done stage feeds the rest though skipped
    assert [s.name for s in kept] == ["a", "b", "c", "d"] and out == {}
    kept, _ = select_stages(stages, set(), only=["?"], skip=["d"])  # patterns: every one-letter name
    assert [s.name for s in kept] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="--only e: no stage of this plan matches; its stages: a, b, c, d"):
        select_stages(stages, set(), only=["e"])


def test_pipeline_runs_part_of_its_plan(tmp_path, capsys):
    cfg = tiny_pipeline(tmp_path / "p")
    plan = run_pipeline(cfg, dry_run=True, echo=lambda m: None, only=["rl_spirl_*"])
    assert plan["to_run"] == ["collect", "skills_spirl_s0", "rl_spirl_mazerandom_v0_s0"]
    assert plan["left_out"] == ["label", "novelty", "rl_nbdi_mazerandom_v0_s0", "rl_sac_mazerandom_v0_s0",
                                "skills_nbdi_s0"]
    plan = run_pipeline(cfg, dry_run=True, echo=lambda m: None, skip=["novelty"])
    assert plan["to_run"] == ["collect", "skills_spirl_s0", "rl_spirl_mazerandom_v0_s0", "rl_sac_mazerandom_v0_s0"]
    # the command line: the same selection, and a pattern that matches nothing is one line, exit 2
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"out": cfg.out, "collect": cfg.collect, "envs": cfg.envs, "methods": ["sac"],
                                    "seeds": [0]}))
    assert main(["pipeline", str(path), "--dry-run", "--skip", "rl_*"]) == 0
    err = capsys.readouterr().err
    assert "leave  rl_sac_mazerandom_v0_s0: skipped (--skip)" in err and "would run" not in err
    assert main(["pipeline", str(path), "--dry-run", "--only", "rl_nbdi_*"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["nbdi: error: --only rl_nbdi_*: no stage of this plan matches; its stages: "
                   "rl_sac_mazerandom_v0_s0"]


def test_a_pipelines_dataset_is_validated_before_any_stage_starts(tmp_path, capsys):
    import h5py
    import numpy as np

    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as f:  # a native file whose observations have no width
        f.attrs["nbdi_format"], f.attrs["nbdi_format_version"], f.attrs["attrs_json"] = "trajectories", 1, "{}"
        f.create_group("steps").update(observations=np.zeros((6, 0), np.float32), actions=np.zeros((6, 1), np.float32))
        eps = f.create_group("episodes")
        eps["starts"], eps["lengths"] = np.array([0, 3]), np.array([3, 3])
        eps.create_dataset("metadata", data=np.array(["{}", "{}"], dtype=object), dtype=h5py.string_dtype())
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"out": str(tmp_path / "run"), "data": str(bad), "methods": ["spirl"],
                                    "envs": ["nbdi/Maze20-v0"], "seeds": [0]}))
    assert main(["pipeline", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.h5: key 'observations'" in err[0] and "zero-sized dimension" in err[0]
    assert not (tmp_path / "run" / "logs").exists()  # no stage started
