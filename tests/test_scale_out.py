"""The pipeline on a local Ray instance (``--backend ray``) and ``nbdi sweep``: the same metrics
as the local backend, a killed stage that resumes, a failing stage reported while an independent
one finishes, a sweep that shares its upstream stages. Skipped where Ray is not installed."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from nbdi.experiments.pipeline import Stage, execute, run_pipeline
from nbdi.runs import read_metrics

from conftest import tiny_pipeline

ray = pytest.importorskip("ray")

from nbdi.experiments.ray_backend import RayOptions  # noqa: E402

TIMING = ("env_steps_per_s", "updates_per_s")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
             object_store_memory=100 * 2**20)
    yield ray
    ray.shutdown()


def _metrics(run: Path) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMING} for row in read_metrics(run)]


def _pendulum_stage(out: Path, name: str, steps: int = 800, deps=(), **sets) -> Stage:
    run = out / name
    argv = ["rl", "--env", "Pendulum-v1", "--method", "sac", "--seed", "0", "--out", str(run), "--steps", str(steps),
            "--envs", "1"]
    config = {"learning_starts": 200, "log_interval": 200, "eval_interval": steps, "eval_episodes": 1,
              "checkpoint_interval": 400, "sac": {"batch_size": 32}, **sets}
    return Stage(name, argv, config, [run / "checkpoints" / "policy.pt"], list(deps), True, True)


@pytest.mark.slow
def test_ray_backend_gives_the_local_backends_metrics(tmp_path, monkeypatch, local_ray):
    """Every stage of the tiny pipeline as a Ray task, with --sync (each task runs in a scratch
    folder of its own, its inputs shipped to it and its outputs back); then its rl stages rerun
    locally on the same inputs give the same metrics, row for row."""
    monkeypatch.chdir(tmp_path)  # --sync ships paths relative to the current folder
    cfg = tiny_pipeline("p", methods=("nbdi", "sac"))
    s = run_pipeline(cfg, echo=lambda m: None, backend="ray", ray_options=RayOptions(sync=True))
    assert set(s["ran"]) == {"collect", "novelty", "label", "skills_nbdi_s0", "rl_nbdi_mazerandom_v0_s0",
                             "rl_sac_mazerandom_v0_s0"} and not s.get("failed")
    assert {row["status"] for row in s["stages"]} == {"ran"} and all(row["node"] for row in s["stages"])
    record = json.loads(Path("p/stages/rl_nbdi_mazerandom_v0_s0.json").read_text())
    assert record["attempts"] == 1 and record["command"].startswith(
        "nbdi --threads 1 rl --env nbdi/MazeRandom-v0")  # one torch thread per CPU the task asks for
    # the outputs and logs came back: the data, the labels, the skills, the agents
    assert Path("p/data.h5").exists() and Path("p/novelty/labels.h5").exists()
    assert "fitting skills" in Path("p/logs/skills_nbdi_s0.log").read_text()
    runs = {m: Path(f"p/rl/{m}_mazerandom_v0_s0") for m in ("nbdi", "sac")}
    on_ray = {m: _metrics(r) for m, r in runs.items()}
    for m in runs:
        Path(f"p/stages/rl_{m}_mazerandom_v0_s0.json").unlink()
    local = run_pipeline(cfg, echo=lambda m: None)
    assert set(local["ran"]) == {"rl_nbdi_mazerandom_v0_s0", "rl_sac_mazerandom_v0_s0"}  # the rest reused
    for m, r in runs.items():
        assert _metrics(r) == on_ray[m] and len(on_ray[m]) == 3, m
    assert "| SAC | NBDI |" in Path("p/report/results.md").read_text()


def _stage_pid(run: Path) -> int | None:
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"nbdi" in cmd and str(run).encode() in cmd:
            return int(proc.name)
    return None


@pytest.mark.slow
def test_a_failing_stage_is_reported_a_killed_one_resumes_and_independent_ones_finish(tmp_path, local_ray):
    """One run of three stages: ``bad`` fails at once (an unknown environment), twice, and is
    reported with its log; ``after_bad``, downstream of it, is skipped; ``killed``, independent of
    both, has its process killed after its first checkpoint, is retried and resumes from it."""
    bad = Stage("bad", ["rl", "--env", "NoSuchEnv-v0", "--method", "sac", "--out", str(tmp_path / "bad"),
                        "--steps", "100"], None, [tmp_path / "bad" / "checkpoints" / "policy.pt"], [], True, True)
    after_bad = _pendulum_stage(tmp_path, "after_bad", deps=["bad"])
    st = _pendulum_stage(tmp_path, "killed", steps=800)
    run = tmp_path / "killed"
    killed = []

    def kill_after_first_checkpoint() -> None:
        deadline = time.time() + 240
        while time.time() < deadline and not (run / "checkpoints" / "last.pt").exists():
            time.sleep(0.05)
        pid = _stage_pid(run)
        if pid is not None:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    watcher = threading.Thread(target=kill_after_first_checkpoint)
    watcher.start()
    messages: list[str] = []
    s = execute([bad, after_bad, st], tmp_path, backend="ray", ray_options=RayOptions(retries=1),
                echo=messages.append)
    watcher.join()
    assert killed, "the stage ended before it could be killed"
    # the failure: reported with its log, its downstream stage skipped
    assert list(s["failed"]) == ["bad"] and s["failed"]["bad"]["attempts"] == 2
    assert "NoSuchEnv-v0" in s["failed"]["bad"]["tail"]
    assert any(m.startswith("FAILED bad") and "NoSuchEnv-v0" in m for m in messages)
    assert not (tmp_path / "after_bad").exists()
    status = {row["stage"]: row["status"] for row in s["stages"]}
    assert status == {"bad": "failed", "after_bad": "skipped (bad failed)", "killed": "ran"}
    table = messages[-1]  # the end-of-run table names every stage with its status
    assert table.splitlines()[0].split() == ["stage", "node", "wall", "time", "attempts", "status"]
    assert "skipped (bad failed)" in table
    # the killed stage: retried, resumed from its checkpoint, finished
    assert s["ran"].keys() == {"killed"}
    record = json.loads((tmp_path / "stages" / "killed.json").read_text())
    assert record["attempts"] == 2
    assert "resumed at" in (run / "log.txt").read_text()
    steps = [int(r["env_steps"]) for r in read_metrics(run)]
    assert steps == sorted(set(steps)) and steps[-1] == 800


def test_a_sweep_shares_its_upstream_stages(tmp_path):
    from nbdi.experiments.sweep import SweepConfig, run_sweep

    base = tiny_pipeline(tmp_path / "unused", methods=("nbdi", "spirl"))
    from nbdi.config import to_dict

    sweep = SweepConfig(pipeline=to_dict(base), out=str(tmp_path / "sweep"), grid={"label_percentile": [90.0, 97.0]})
    s = run_sweep(sweep, dry_run=True, echo=lambda m: None)
    # per member: collect, novelty, label, skills x 2, rl x 2; the percentile changes label and NBDI's
    # skills and agent only: collect, novelty, SPiRL's skills and agent run once
    assert (s["stages_planned"], s["stages_unique"]) == (14, 10)
    names = s["to_run"]
    assert sum(n.endswith("/collect") for n in names) == 1 and sum(n.endswith("/novelty") for n in names) == 1
    assert sum(n.endswith("/label") for n in names) == 2 and sum(n.endswith("/rl_spirl_mazerandom_v0_s0")
                                                                 for n in names) == 1


def test_a_sweep_runs_on_ray_and_reports_by_the_swept_values(tmp_path, local_ray):
    from nbdi.experiments.sweep import SweepConfig, run_sweep

    base = {"envs": ["Pendulum-v1"], "methods": ["sac"], "seeds": [0],
            "rl": {"steps": 400, "envs": 1, "learning_starts": 200, "log_interval": 200, "eval_interval": 400,
                   "eval_episodes": 1, "checkpoint_interval": 400, "sac": {"batch_size": 32}}}
    sweep = SweepConfig(pipeline=base, out=str(tmp_path / "sweep"), grid={"rl.sac.lr": [1e-4, 3e-4]})
    s = run_sweep(sweep, echo=lambda m: None, backend="ray", ray_options=RayOptions())
    assert (s["stages_planned"], s["stages_unique"]) == (2, 2) and len(s["ran"]) == 2
    assert sorted(Path(m["out"]).name for m in s["members"]) == ["lr-0.0001", "lr-0.0003"]
    for m in s["members"]:
        cfg = (Path(m["out"]) / "rl" / "sac_pendulum_v1_s0" / "config.yaml").read_text()
        assert f"lr: {m['overrides']['rl.sac.lr']}" in cfg
    results = (tmp_path / "sweep" / "report" / "results.md").read_text()
    assert "| sac [rl.sac.lr=0.0001] | sac [rl.sac.lr=0.0003] |" in results
    # a second call reuses both members' stages
    again = run_sweep(sweep, echo=lambda m: None, backend="ray", ray_options=RayOptions())
    assert again["ran"] == {} and len(again["reused"]) == 2


def test_the_ray_flags_need_the_ray_backend(tmp_path, capsys):
    from nbdi.cli import main

    cfg = tmp_path / "p.yaml"
    cfg.write_text("methods: [sac]\nenvs: [Pendulum-v1]\n")
    assert main(["pipeline", str(cfg), "--sync", "--dry-run"]) == 2
    assert "--sync: options of --backend ray" in capsys.readouterr().err


def test_a_node_that_cannot_see_the_run_folder_is_named(tmp_path, local_ray, monkeypatch):
    """The start-up check: the local node sees the run folder (no error, no token left behind);
    a node whose file system lacks it (here: a probe that looks under another mount, as a node
    without the shared disk would) is named in the error, with --sync as the way out."""
    from nbdi.experiments import ray_backend

    out = tmp_path / "run"
    ray_backend.check_shared_folder(local_ray, out)
    assert out.is_dir() and not list(out.glob(".nbdi-ray-check-*"))
    sees, root = ray_backend._sees, str(tmp_path)

    def without_the_shared_disk(path: str, token: str):
        return sees(path.replace(root, "/no-shared-disk", 1), token)

    monkeypatch.setattr(ray_backend, "_sees", without_the_shared_disk)
    with pytest.raises(RuntimeError, match=r"1 of 1 nodes cannot see the run folder .*\(FileNotFoundError: .*--sync"):
        ray_backend.check_shared_folder(local_ray, out)
    assert not list(out.glob(".nbdi-ray-check-*"))
