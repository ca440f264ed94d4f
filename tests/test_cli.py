import json
import subprocess
import sys

import numpy as np
import pytest

from nbdi.cli import build_parser, main
from nbdi.data import TrajectoryDataset, save_dataset
from nbdi.runs import read_metrics
from tests.conftest import SPIRL_SAMPLE, make_episodes


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "nbdi", *map(str, args)], capture_output=True, text=True)


@pytest.fixture
def native_file(tmp_path):
    return save_dataset(TrajectoryDataset.from_episodes(make_episodes(6, images=True)), tmp_path / "d.h5")


def test_inspect_json(native_file):
    r = run_cli("data", "inspect", native_file, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["format"] == "native" and info["episodes"] == 6
    assert info["transitions"] == sum(info["keys"]["actions"]["shape"][:1])
    assert info["keys"]["images"] == {"shape": [info["transitions"], 8, 8, 3], "step_shape": [8, 8, 3],
                                      "dtype": "uint8"}
    assert set(info["episode_length"]) == {"min", "mean", "max"}


@pytest.mark.skipif(not SPIRL_SAMPLE.exists(), reason="real SPiRL sample not present")
def test_inspect_real_spirl_sample():
    r = run_cli("data", "inspect", SPIRL_SAMPLE, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["format"] == "spirl" and info["episodes"] == 10
    assert info["keys"]["observations"]["step_shape"] == [4]


def test_truncated_file_clear_error_no_traceback(native_file, tmp_path):
    data = native_file.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 3])
    r = run_cli("data", "inspect", cut)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert str(cut) in r.stderr and "truncated" in r.stderr


def test_convert_and_refuse_overwrite(native_file, tmp_path):
    dst = tmp_path / "copy.h5"
    assert run_cli("data", "convert", native_file, dst).returncode == 0
    r = run_cli("data", "convert", native_file, dst)
    assert r.returncode == 2 and "exists; pass --overwrite" in r.stderr
    assert run_cli("data", "convert", native_file, dst, "--force").returncode == 0


def test_sample_same_seed_identical_metrics(native_file, tmp_path):
    def sample(out, seed):
        rc = main(["data", "sample", str(native_file), "--out", str(out), "--seed", str(seed),
                   "--batches", "5", "--batch-size", "16", "--length", "4"])
        assert rc == 0
        return (out / "metrics.csv").read_text()

    a, b, c = sample(tmp_path / "a", 1), sample(tmp_path / "b", 1), sample(tmp_path / "c", 2)
    assert a == b and a != c
    rows = read_metrics(tmp_path / "a")
    assert len(rows) == 5 and float(rows[0]["valid_fraction"]) == 1.0
    assert (tmp_path / "a" / "config.yaml").read_text().count("seed: 1") == 1
    assert "sampling 5 batches" in (tmp_path / "a" / "log.txt").read_text()


def test_run_folder_not_overwritten_by_accident(native_file, tmp_path):
    args = ["data", "sample", str(native_file), "--out", str(tmp_path / "r"), "--batches", "2", "--length", "4"]
    assert main(args) == 0
    assert main(args) == 2  # refuses: folder exists
    # --overwrite replaces the previous run's results, checkpoints included (a stale last.pt would be
    # resumed as the new run's), and leaves what the run did not make
    stale = tmp_path / "r" / "checkpoints" / "last.pt"
    stale.write_text("the previous run's")
    (tmp_path / "r" / "notes.txt").write_text("mine")
    assert main(args + ["--overwrite"]) == 0
    assert len(read_metrics(tmp_path / "r")) == 2
    assert not stale.exists() and (tmp_path / "r" / "notes.txt").read_text() == "mine"


def test_sample_config_file_and_set(native_file, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("batch_size: 8\nlength: 3\n")
    assert main(["data", "sample", str(native_file), "--out", str(tmp_path / "r"), "--config", str(cfg),
                 "--set", "batches=3", "--set", "min_length=2"]) == 0
    text = (tmp_path / "r" / "config.yaml").read_text()
    assert "batch_size: 8" in text and "batches: 3" in text and "min_length: 2" in text
    assert main(["data", "sample", str(native_file), "--out", str(tmp_path / "q"), "--set", "nope=1"]) == 2


def _all_subparsers(parser, prefix=()):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield prefix + (name,), sub
                yield from _all_subparsers(sub, prefix + (name,))


def test_every_command_has_help():
    commands = list(_all_subparsers(build_parser()))
    names = {" ".join(c) for c, _ in commands}
    assert {"data", "data inspect", "data convert", "demo"} <= names
    for cmd, sub in commands:
        text = sub.format_help()
        assert sub.description, f"nbdi {' '.join(cmd)} has no description"
        assert "usage: nbdi" in text


def test_synthetic_t_junction(tmp_path):
    assert main(["data", "synthetic", "--out", str(tmp_path / "t.h5"), "--episodes", "10", "--images"]) == 0
    from nbdi.data import load_dataset

    ds = load_dataset(tmp_path / "t.h5")
    assert ds.num_episodes == 10 and ds.step_shape("images") == (32, 32, 3)
    # the agent goes straight up, then sideways, turning at the junction step
    ep, meta = ds.episode(0), ds.metadata[0]
    j = meta["junction_step"]
    assert np.sign(ep["actions"][j + 1, 0]) == meta["turn"] and ep["actions"][: j, 1].min() > 0.5
    ds.close()


def test_threads_option_sets_torch_threads_and_rejects_nonsense(native_file, capsys):
    import torch

    before = torch.get_num_threads()
    try:
        assert main(["--threads", "1", "data", "inspect", str(native_file)]) == 0
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    for bad in ("0", "two"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["--threads", bad, "data", "inspect", "x"])
        assert "expected a whole number >= 1" in capsys.readouterr().err


def test_help_does_not_import_torch():
    """The command line builds its parser without the heavy libraries (they load in the handlers),
    so that `nbdi --help` answers at once."""
    import subprocess
    import sys

    code = ("import sys, nbdi.cli; nbdi.cli.build_parser(); "
            "heavy = [m for m in ('torch', 'mujoco', 'gymnasium_robotics') if m in sys.modules]; "
            "assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_summary_lines_are_strict_json(tmp_path):
    """A missing number in a command's summary is null, never a bare NaN (Pendulum has no success
    rate); a strict parser reads the line."""
    from nbdi.io import json_line

    assert json.loads(json_line({"a": float("nan"), "b": [np.float32(1.5), float("inf")], "c": np.int64(3)})) == \
        {"a": None, "b": [1.5, None], "c": 3}
    r = run_cli("rl", "--env", "Pendulum-v1", "--method", "sac", "--steps", "64", "--envs", "2", "--out",
                str(tmp_path / "run"), "--set", "learning_starts=32", "--set", "eval_interval=64", "--set",
                "eval_episodes=1")
    assert r.returncode == 0, r.stderr[-800:]

    def no_constants(name):
        raise AssertionError(f"{name} in a summary line")
    summary = json.loads(r.stdout.strip().splitlines()[-1], parse_constant=no_constants)
    assert summary["final_eval_success"] is None and isinstance(summary["final_eval_return"], float)


def test_our_environments_print_no_third_party_notice():
    """Building the kitchen (gymnasium-robotics) prints nothing on stderr: its Adroit reward-version
    notice is dropped where the environments are imported."""
    code = ("import gymnasium as gym, nbdi.envs; gym.make('nbdi/KitchenMKBL-v0').reset(seed=0); "
            "gym.make('nbdi/Maze30-v0')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr[-800:]


def test_readme_python_examples_run(tmp_path):
    """Every ```python block of the README runs as written (from a scratch folder, as a user's
    working directory), twice in a row, so the README cannot drift from the API."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks
    for code in blocks:
        for attempt in ("first", "second"):
            r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
            assert r.returncode == 0, f"README example failed on its {attempt} run:\n{code}\n{r.stderr[-1500:]}"


def _readme_commands() -> list[str]:
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    lines = []
    for block in re.findall(r"```(?:bash|sh|console)?\n(.*?)```", readme, flags=re.S):
        for line in block.splitlines():
            line = line.strip().removeprefix("$ ")
            if line.startswith("nbdi "):
                lines.append(line.split(" #")[0].strip())
    return lines


def test_readme_commands_name_real_commands_and_flags():
    """Every `nbdi ...` line of the README (synopsis and examples): the command exists, every flag
    it shows is one that command accepts, and a line without placeholders parses as written."""
    import re
    import shlex

    commands = dict(_all_subparsers(build_parser()))
    root = build_parser()
    lines = _readme_commands()
    assert len(lines) >= 15
    for line in lines:
        words = shlex.split(line)[1:]
        while words and words[0].startswith("--"):  # nbdi's own options (--threads N) come first
            words = words[2:] if words[0] in ("--threads",) else words[1:]
        path: tuple[str, ...] = ()
        while words and path + (words[0],) in commands:
            path, words = path + (words[0],), words[1:]
        parser = commands.get(path, root)
        known = set(parser._option_string_actions) | set(root._option_string_actions)
        for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", line):
            assert flag in known, f"README: `{line}`: nbdi {' '.join(path)} has no {flag}"
        if not re.search(r"\[|\||\b[A-Z][A-Z0-9_:]+\b", line):  # no placeholder: the line as it is
            try:
                build_parser().parse_args(shlex.split(line)[1:])
            except SystemExit as exc:  # --help exits 0
                if exc.code:
                    raise AssertionError(f"README: `{line}` does not parse") from exc


def test_freed_large_allocations_stay_in_the_heap():
    """After ``reuse_large_allocations``, a freed 200 MB block stays in the process's heap (glibc's
    free bytes grow by it) instead of going back to the system, so the next step reuses its pages."""
    import ctypes

    import torch

    from nbdi.memory import _libc, reuse_large_allocations

    libc = _libc()
    if libc is None or not hasattr(libc, "mallinfo2"):
        pytest.skip("not glibc >= 2.33")

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                         "fsmblks", "uordblks", "fordblks", "keepcost")]

    libc.mallinfo2.restype = MallInfo2
    assert reuse_large_allocations()
    mapped = libc.mallinfo2().hblkhd
    x = torch.empty(50_000_000)  # 200 MB, above glibc's default mmap threshold (at most 32 MB)
    assert libc.mallinfo2().hblkhd - mapped < 200_000_000  # not an mmapped block
    heap = libc.mallinfo2().arena
    del x
    # freed into the heap and kept there (not trimmed back to the system), free for the next step
    # (measured as absolutes: the block may have reused free space an earlier test left in the heap)
    assert libc.mallinfo2().arena >= heap - 10_000_000 and libc.mallinfo2().fordblks >= 190_000_000
