"""Fault injection: malformed inputs through the command line, as a user runs it (subprocesses).

Each case of the table is a broken dataset; `nbdi data inspect` and `nbdi data convert` (with
--force over a good file) must exit 2 with one line that names the problem, print no traceback,
and leave the destination byte for byte as it was, with no temporary file beside it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from nbdi.data import save_dataset
from nbdi.data.dataset import TrajectoryDataset

from conftest import make_episodes


def _native(path: Path) -> Path:
    save_dataset(TrajectoryDataset.from_episodes(make_episodes(4, seed=1)), path)
    return path


def _patch(path: Path, edit) -> Path:
    _native(path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def _replace(f: h5py.File, key: str, value) -> None:
    del f[key]
    f[key] = value


def missing_actions_d4rl(d: Path) -> Path:
    p = d / "noact.hdf5"
    with h5py.File(p, "w") as f:
        f["observations"] = np.zeros((10, 3), np.float32)
        f["terminals"] = np.zeros(10, bool)
    return p


def mismatched_lengths(d: Path) -> Path:
    return _patch(d / "rows.h5", lambda f: _replace(f, "steps/actions", f["steps/actions"][:-2]))


def nan_observations(d: Path) -> Path:
    def edit(f):
        obs = f["steps/observations"][...]
        obs[3, 1] = np.nan
        _replace(f, "steps/observations", obs)
    return _patch(d / "nan.h5", edit)


def zero_width_observations(d: Path) -> Path:
    return _patch(d / "width0.h5", lambda f: _replace(f, "steps/observations",
                                                      np.zeros((f["steps/actions"].shape[0], 0), np.float32)))


def zero_width_actions_d4rl(d: Path) -> Path:
    p = d / "act0.hdf5"
    with h5py.File(p, "w") as f:
        f["observations"] = np.zeros((10, 3), np.float32)
        f["actions"] = np.zeros((10, 0), np.float32)
        f["terminals"] = np.zeros(10, bool)
    return p


def negative_discrete_actions(d: Path) -> Path:
    def edit(f):
        n = f["steps/actions"].shape[0]
        _replace(f, "steps/actions", np.arange(n, dtype=np.int64) % 3 - 1)
    return _patch(d / "negact.h5", edit)


def empty_episode(d: Path) -> Path:
    def edit(f):
        lengths = f["episodes/lengths"][...]
        lengths[1] = 0
        _replace(f, "episodes/lengths", lengths)
    return _patch(d / "empty.h5", edit)


def inconsistent_index(d: Path) -> Path:
    def edit(f):
        starts = f["episodes/starts"][...]
        starts[2] -= 1
        _replace(f, "episodes/starts", starts)
    return _patch(d / "index.h5", edit)


def steps_is_a_dataset(d: Path) -> Path:
    return _patch(d / "steps.h5", lambda f: _replace(f, "steps", np.zeros(3)))


def spirl_traj_is_a_dataset(d: Path) -> Path:
    folder = d / "spirl" / "batch0"
    folder.mkdir(parents=True)
    with h5py.File(folder / "rollout_0.h5", "w") as f:
        f["traj0"] = np.zeros(3)
    return d / "spirl"


def zero_bytes(d: Path) -> Path:
    p = d / "zero.h5"
    p.write_bytes(b"")
    return p


def truncated(d: Path) -> Path:
    p = _native(d / "cut.h5")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    return p


def not_hdf5(d: Path) -> Path:
    p = d / "text.h5"
    p.write_text("observations,actions\n1,2\n")
    return p


def symlink_loop(d: Path) -> Path:
    os.symlink(d / "loop_b", d / "loop_a")
    os.symlink(d / "loop_a", d / "loop_b")
    return d / "loop_a"


CASES = {  # name: (builder, a fragment the one-line message must contain)
    "missing key (D4RL actions)": (missing_actions_d4rl, "key 'actions' is missing"),
    "mismatched lengths": (mismatched_lengths, "mismatched lengths"),
    "NaN observations": (nan_observations, "key 'observations'"),
    "empty episode": (empty_episode, "empty: 0 steps"),
    "negative discrete actions": (negative_discrete_actions, "discrete indices 0, 1, ...: found -1"),
    "zero-width observations (native)": (zero_width_observations, "key 'observations': per-step shape (0,)"),
    "zero-width actions (D4RL)": (zero_width_actions_d4rl, "key 'actions': per-step shape (0,)"),
    "inconsistent native index": (inconsistent_index, "does not follow the previous episode"),
    "group vs dataset (native steps)": (steps_is_a_dataset, "expected a group of per-step arrays"),
    "group vs dataset (SPiRL traj0)": (spirl_traj_is_a_dataset, "expected a group of per-step arrays"),
    "zero-byte file": (zero_bytes, "cannot open"),
    "truncated file": (truncated, "truncated"),
    "not HDF5": (not_hdf5, "not a readable HDF5 file"),
    "symlink loop": (symlink_loop, "loops back on itself"),
}


def nbdi(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nbdi", *map(str, argv)], capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"})


def error_lines(r: subprocess.CompletedProcess) -> list[str]:
    """stderr without the progress bars' lines."""
    return [line for line in r.stderr.replace("\r", "\n").splitlines() if line.strip() and "it/s" not in line
            and "ep/s" not in line and "%|" not in line]


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_input_is_one_clear_line_and_changes_nothing(tmp_path, case):
    build, fragment = CASES[case]
    src = build(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    dst = _native(out / "good.h5")
    before = dst.read_bytes()
    for argv in (["data", "inspect", src], ["data", "convert", src, dst, "--force"]):
        r = nbdi(*argv)
        lines = error_lines(r)
        assert r.returncode == 2, (argv, r.stderr[-2000:])
        assert "Traceback" not in r.stderr, r.stderr[-2000:]
        assert len(lines) == 1 and lines[0].startswith("nbdi: error: ") and fragment in lines[0], lines
    assert dst.read_bytes() == before
    assert [p.name for p in out.iterdir()] == ["good.h5"]


def test_unusable_output_paths_are_one_line(tmp_path):
    src = _native(tmp_path / "good.h5")
    (tmp_path / "folder").mkdir()
    for dst, fragment in ((tmp_path / "folder", "is a folder"), (src / "x.h5", "a file is in the way")):
        r = nbdi("data", "convert", src, dst, "--force")
        lines = error_lines(r)
        assert r.returncode == 2 and "Traceback" not in r.stderr and len(lines) == 1 and fragment in lines[0], lines


def test_a_killed_collect_restarts_with_the_flag_its_refusal_names(tmp_path):
    """kill -9 in the middle of `nbdi collect maze`: the refusal to rerun names a flag collect
    accepts (--resume), the rerun with it removes the killed writer's temporary file and writes the
    same dataset as an uninterrupted collection; --resume over a finished one keeps it."""
    import signal
    import time

    out, ref = tmp_path / "demos.h5", tmp_path / "ref.h5"
    argv = ["collect", "maze", "--episodes", "30", "--seed", "3", "--json"]
    proc = subprocess.Popen([sys.executable, "-m", "nbdi", *argv, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while not list(tmp_path.glob(".demos.h5.*")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    leftovers = list(tmp_path.glob(".demos.h5.*"))
    if out.exists() or not leftovers:
        pytest.skip("the collection finished before it could be killed")
    r = nbdi(*argv, "--out", out)
    assert r.returncode == 2 and "--resume" in error_lines(r)[0]
    r = nbdi(*argv, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr[-1500:]
    assert not any(p.exists() for p in leftovers)
    assert nbdi(*argv, "--out", ref).returncode == 0
    with h5py.File(out) as a, h5py.File(ref) as b:
        for key in ("steps/observations", "steps/actions", "episodes/lengths"):
            np.testing.assert_array_equal(a[key][...], b[key][...])
    before = out.stat().st_mtime_ns
    assert nbdi(*argv, "--out", out, "--resume").returncode == 0 and out.stat().st_mtime_ns == before


def _d4rl_file(path: Path, n: int = 1500, length: int = 50) -> Path:
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        f["observations"] = rng.standard_normal((n * length, 60)).astype(np.float32)
        f["actions"] = rng.standard_normal((n * length, 9)).astype(np.float32)
        timeouts = np.zeros(n * length, bool)
        timeouts[length - 1::length] = True
        f["timeouts"] = timeouts
    return path


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_an_interrupted_convert_stops_and_leaves_nothing(tmp_path, sig):
    """SIGINT or SIGTERM in the middle of `nbdi data convert`: the command stops within a second,
    exits non-zero, and leaves neither the output nor a temporary file."""
    import signal
    import time

    src, dst = _d4rl_file(tmp_path / "big.hdf5", n=4000), tmp_path / "out.h5"
    proc = subprocess.Popen([sys.executable, "-m", "nbdi", "data", "convert", str(src), str(dst)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not list(tmp_path.glob(".out.h5.*")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    if proc.poll() is not None:
        pytest.skip("the conversion finished before it could be interrupted")
    time.sleep(0.2)
    sent = time.time()
    proc.send_signal(getattr(signal, sig))
    err = proc.communicate(timeout=30)[1]
    assert time.time() - sent < 1.5, "the command took more than a second to stop"
    assert proc.returncode != 0 and "interrupted" in err and "Traceback" not in err
    assert not dst.exists() and not list(tmp_path.glob(".out.h5.*"))


@pytest.mark.parametrize("delay", [0.0, 0.15, 0.4])
def test_a_killed_convert_reruns_to_the_same_file(tmp_path, delay):
    """kill -9 at several points of `nbdi data convert` over an existing good file (--overwrite):
    the destination is untouched until the rename; the rerun (same command) removes the killed
    writer's temporary file and writes the same data as an uninterrupted conversion."""
    import signal
    import time

    src = _d4rl_file(tmp_path / "d4rl.hdf5")
    dst, ref = tmp_path / "out.h5", tmp_path / "ref.h5"
    assert nbdi("data", "convert", src, ref).returncode == 0
    good = _native(dst).read_bytes()
    proc = subprocess.Popen([sys.executable, "-m", "nbdi", "data", "convert", str(src), str(dst), "--overwrite"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while not list(tmp_path.glob(".out.h5.*")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if proc.returncode == 0:
        pytest.skip("the conversion finished before it could be killed")
    assert dst.read_bytes() == good  # a killed convert leaves the destination as it was
    leftovers = list(tmp_path.glob(".out.h5.*"))
    r = nbdi("data", "convert", src, dst, "--overwrite")
    assert r.returncode == 0, r.stderr[-1500:]
    assert not any(p.exists() for p in leftovers)
    with h5py.File(dst) as a, h5py.File(ref) as b:
        for key in ("steps/observations", "steps/actions", "episodes/lengths", "episodes/starts"):
            np.testing.assert_array_equal(a[key][...], b[key][...])


def test_invalid_yaml_config_is_one_line(tmp_path):
    """A config file that is not valid YAML (to any command, and to the pipeline): exit 2, one line
    naming the file, the problem and where."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: 1\n b: 2\n")
    for argv in (("novelty", "fit", "--config", bad, "--data", tmp_path / "x.h5", "--out", tmp_path / "o"),
                 ("pipeline", bad)):
        r = nbdi(*argv)
        lines = error_lines(r)
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, lines
        assert "bad.yaml: not valid YAML (mapping values are not allowed here at line 2, column 3)" in lines[0]


def test_resume_drops_metric_rows_after_the_checkpoint_and_a_row_cut_short(tmp_path):
    from types import SimpleNamespace

    from nbdi.rl.train import _truncate_metrics
    from nbdi.runs import read_metrics

    path = tmp_path / "metrics.csv"
    # the last row is what a kill in the middle of an append leaves: "30000" cut to "3"
    path.write_text("env_steps,return\n10000,0.5\n20000,1.0\n25000,1.5\n3")
    _truncate_metrics(SimpleNamespace(metrics_path=path), 20000)
    assert [r["env_steps"] for r in read_metrics(path)] == ["10000", "20000"]


@pytest.mark.slow
def test_an_interrupted_rl_run_stops_leaves_no_temporaries_and_resumes(tmp_path):
    """SIGTERM in the middle of `nbdi rl` (environments in a worker process): exit 143 with one
    line, no temporary file left in the run folder, and `--resume` finishes the run."""
    import signal
    import time

    from nbdi.runs import read_metrics

    run = tmp_path / "run"
    argv = [sys.executable, "-m", "nbdi", "--threads", "1", "rl", "--env", "Pendulum-v1", "--method", "sac",
            "--steps", "1600", "--envs", "2", "--out", str(run), "--set", "learning_starts=200",
            "--set", "checkpoint_interval=400", "--set", "log_interval=400", "--set", "eval_interval=1000",
            "--set", "eval_episodes=1", "--set", "env_workers=1", "--set", "updates_per_choice=0.25",
            # small networks on the eager update: the test is of the signal and the resume
            "--set", "sac.update=analytic", "--set", "sac.critic_hidden=64", "--set", "sac.actor_hidden=64"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (run / "checkpoints" / "last.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=30)[1]
    assert proc.returncode == 143 and "interrupted" in err and "Traceback" not in err
    # (RUN/.lock, the run's writer lock, stays: it is no temporary, and a lock nobody holds is free)
    assert not [p for p in run.rglob(".*") if p.is_file() and p.name != ".lock"], "a temporary file was left behind"
    done = subprocess.run(argv + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-800:]
    assert float(read_metrics(run)[-1]["env_steps"]) == 1600


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text in cmdline.read_bytes().decode(errors="replace"):
                found.append(int(cmdline.parent.name))
        except OSError:  # the process ended while we looked
            pass
    return found


def test_an_interrupted_pipeline_stops_its_running_stages(tmp_path):
    """SIGTERM to `nbdi pipeline` while two rl stages run side by side: the stages get the signal
    and stop, the pipeline exits 143 with one line, no stage process outlives it, and the next run
    continues both stages with --resume. (A SAC-only pipeline has no collect stage.)"""
    import signal
    import time

    import yaml

    out = tmp_path / "p"
    cfg = {"out": str(out), "envs": ["Pendulum-v1"], "methods": ["sac"], "seeds": [0, 1], "parallel": 2,
           "rl": {"steps": 200000, "envs": 2, "learning_starts": 200, "checkpoint_interval": 400,
                  "log_interval": 400, "eval_interval": 100000, "updates_per_choice": 0.25}}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(cfg))
    proc = subprocess.Popen([sys.executable, "-m", "nbdi", "pipeline", str(tmp_path / "p.yaml")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs = [out / "rl" / f"sac_pendulum_v1_s{s}" / "checkpoints" / "last.pt" for s in (0, 1)]
    deadline = time.time() + 180
    while not all(p.exists() for p in runs) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert proc.poll() is None and all(p.exists() for p in runs)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "interrupted" in err and "Traceback" not in err
    assert _processes_mentioning(str(out)) == []
    plan = subprocess.run([sys.executable, "-m", "nbdi", "pipeline", str(tmp_path / "p.yaml"), "--dry-run"],
                          capture_output=True, text=True, timeout=120)
    assert '"to_run": ["rl_sac_pendulum_v1_s0", "rl_sac_pendulum_v1_s1"]' in plan.stdout
    from nbdi.config import load_config
    from nbdi.experiments.pipeline import PipelineConfig, _command
    from nbdi.experiments.pipeline import plan as make_plan

    stages = make_plan(load_config(PipelineConfig, tmp_path / "p.yaml", []))
    assert [st.name for st in stages] == ["rl_sac_pendulum_v1_s0", "rl_sac_pendulum_v1_s1"]
    for st in stages:
        assert "--resume" in _command(out, st, threads=1)


def test_an_interrupt_after_a_failed_stage_stops_the_stages_still_running(tmp_path):
    """One rl stage fails at once (an unknown environment) while another runs: the pipeline waits
    for the running one; SIGTERM then stops it too, and no stage process outlives the pipeline."""
    import signal
    import time

    import yaml

    out = tmp_path / "p"
    cfg = {"out": str(out), "envs": ["Pendulum-v1", "NoSuchEnv-v0"], "methods": ["sac"], "seeds": [0], "parallel": 2,
           "rl": {"steps": 200000, "envs": 2, "learning_starts": 200, "checkpoint_interval": 400,
                  "log_interval": 400, "eval_interval": 100000, "updates_per_choice": 0.25}}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(cfg))
    proc = subprocess.Popen([sys.executable, "-m", "nbdi", "pipeline", str(tmp_path / "p.yaml")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    running = out / "rl" / "sac_pendulum_v1_s0" / "checkpoints" / "last.pt"
    failed = out / "logs" / "rl_sac_nosuchenv_v0_s0.log"
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None and not (
            running.exists() and failed.exists() and "NoSuchEnv-v0" in failed.read_text()):
        time.sleep(0.1)
    time.sleep(1.0)  # the failed stage's thread has returned; the pool now waits for the other
    assert proc.poll() is None and running.exists()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "Traceback" not in err
    assert "failed rl_sac_nosuchenv_v0_s0; waiting for rl_sac_pendulum_v1_s0" in err  # not a silent wait
    assert _processes_mentioning(str(out)) == []


def test_a_failed_stage_is_one_error_and_an_interrupted_offline_fit_starts_again(tmp_path):
    """A pipeline whose only stage fails exits 1 with the stage's name and log, no traceback of the
    driver; an offline stage whose folder holds an interrupted fit (no record) reruns with
    --overwrite (it has no --resume), not into `nbdi offline fit`'s refusal of a non-empty folder."""
    import yaml

    from nbdi.config import load_config
    from nbdi.experiments.pipeline import PipelineConfig, _command
    from nbdi.experiments.pipeline import plan as make_plan

    out = tmp_path / "p"
    cfg = {"out": str(out), "envs": ["NoSuchEnv-v0"], "methods": ["sac"], "seeds": [0], "rl": {"steps": 1000}}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(cfg))
    proc = subprocess.run([sys.executable, "-m", "nbdi", "pipeline", str(tmp_path / "p.yaml")], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "nbdi: error: stage rl_sac_nosuchenv_v0_s0 failed (exit 2); see " in proc.stderr
    (tmp_path / "q.yaml").write_text(yaml.safe_dump({**cfg, "envs": ["Pendulum-v1"], "methods": ["bc-sac"]}))
    offline = next(st for st in make_plan(load_config(PipelineConfig, tmp_path / "q.yaml", []))
                   if st.name == "offline_bc")
    (out / "offline_bc").mkdir(parents=True)
    (out / "offline_bc" / "config.yaml").write_text("algo: bc\n")
    argv = _command(out, offline)
    assert "--overwrite" in argv and "--resume" not in argv


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            pass
    return found


def test_an_interrupted_collect_with_workers_stops_them_at_once(tmp_path):
    """SIGINT to `nbdi collect maze --workers 2` mid-run: the queued episodes are dropped (not run
    to the end first), the worker processes end with it, nothing is published or left behind."""
    import signal
    import time

    out = tmp_path / "demos.h5"
    metrics = tmp_path / "demos.collect" / "metrics.csv"
    proc = subprocess.Popen([sys.executable, "-m", "nbdi", "collect", "maze", "--episodes", "4000", "--workers", "2",
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # wait for the first episodes: both workers are then past their start-up imports. A worker
    # killed while importing MuJoCo's stack orphans glfw's version-probe subprocess, whose own
    # BrokenPipeError traceback (third-party, not nbdi's) would land on the shared stderr.
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not (
            metrics.is_file() and len(metrics.read_text().splitlines()) >= 2):
        time.sleep(0.05)
    # the pool's workers (not multiprocessing's resource tracker, which ends on its own)
    workers = [c for c in _children(proc.pid) if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert proc.poll() is None and len(workers) == 2
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert time.time() - sent < 10, "the queued episodes ran before the command stopped"
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert "leaked" not in err  # the pool's semaphores were released (the resource tracker says so otherwise)
    time.sleep(0.5)
    assert not [w for w in workers if Path(f"/proc/{w}").exists()]
    assert not out.exists() and not list(tmp_path.glob(".demos.h5.*"))


def _hold(folder: Path, pipeline: bool = False) -> subprocess.Popen:
    """A process that holds ``folder`` (as a run, or as a pipeline's folder) until it is killed."""
    take = ("from nbdi.runs import FolderLock; from nbdi.experiments.pipeline import PIPELINE_LOCK; "
            "FolderLock(sys.argv[1], PIPELINE_LOCK)" if pipeline else
            "from nbdi.runs import Run; Run(sys.argv[1], resume=True)")
    proc = subprocess.Popen([sys.executable, "-c", f"import sys, time; {take}; print('held', flush=True); "
                             "time.sleep(300)", str(folder)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_run_folder_in_use_by_another_process_is_refused_and_left_as_it_was(tmp_path):
    """A second writer (resume or --overwrite) of a run folder another process holds is refused
    with the holder's pid, before anything is removed; once the holder is killed (no clean-up of
    its own), the folder opens again. The same process may reopen its own folder."""
    import signal

    from nbdi.runs import Run, RunFolderError

    run = tmp_path / "run"
    with Run(run) as r:
        r.log_metrics({"step": 1})
        with Run(run, resume=True):  # one process, twice: allowed
            pass
    (run / "checkpoints" / "last.pt").write_bytes(b"state")
    holder = _hold(run)
    try:
        for kwargs in ({"resume": True}, {"overwrite": True}):
            with pytest.raises(RunFolderError, match=f"in use by pid {holder.pid}"):
                Run(run, **kwargs)
        assert (run / "checkpoints" / "last.pt").read_bytes() == b"state"
        assert (run / "metrics.csv").read_text().splitlines() == ["step", "1"]
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    with Run(run, overwrite=True):
        assert not (run / "checkpoints" / "last.pt").exists()
    # a folder that holds nothing but a lock file left behind counts as empty
    (tmp_path / "fresh").mkdir()
    (tmp_path / "fresh" / ".lock").write_text("pid 1\n")
    Run(tmp_path / "fresh").close()


def test_a_second_pipeline_into_the_same_folder_is_refused(tmp_path):
    """`nbdi pipeline` while another pipeline holds its folder: exit 2, one line naming the folder
    and the holder's pid, and no stage started (no stage record, config or log written)."""
    import signal

    import yaml

    out = tmp_path / "p"
    (tmp_path / "p.yaml").write_text(yaml.safe_dump({"out": str(out), "envs": ["Pendulum-v1"], "methods": ["sac"],
                                                     "seeds": [0], "rl": {"steps": 400}}))
    holder = _hold(out, pipeline=True)
    try:
        res = subprocess.run([sys.executable, "-m", "nbdi", "pipeline", str(tmp_path / "p.yaml")],
                             capture_output=True, text=True, timeout=120)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert str(out) in res.stderr and f"in use by pid {holder.pid}" in res.stderr
    assert sorted(p.name for p in out.iterdir()) == [".pipeline.lock"]
