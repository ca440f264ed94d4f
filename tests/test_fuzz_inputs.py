"""Property-based bad input: generated native HDF5, D4RL-style HDF5 and Minari datasets, malformed in
the ways a file from elsewhere can be (zero, one or mismatched widths and lengths, dtypes a stage cannot use,
missing and extra keys, NaN and inf, episode boundaries none / every step / out of range), run
through the commands that read data. Every case exits 0 with the data's description, or 2 with
one line and no traceback; a case built to be well-formed must exit 0 and one built malformed
must not; a destination that existed before a refused command is byte-identical after it.

The suite's profile is a fixed seed and a small example budget (40 cases through the reading
commands, 8 through the training ones); ``make fuzz`` runs the deep one (``NBDI_FUZZ_EXAMPLES=2000``).
A Minari case is a dataset folder written as Minari writes one (``data/main_data.hdf5``, one group
per episode with ``T + 1`` observations for ``T`` actions, and ``data/metadata.json`` with the
spaces), read through the ``minari`` package; its extra key is a numeric ``infos`` entry, and its
broken boundary is an episode with as many observations as actions.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, seed, settings
from hypothesis import strategies as st

from nbdi.cli import main
from nbdi.data import TrajectoryDataset, save_dataset

EXAMPLES = int(os.environ.get("NBDI_FUZZ_EXAMPLES", "40"))
FLOATS = ("float16", "float32", "float64")
DTYPES = (*FLOATS, "int32", "int64", "bool")


@dataclass
class Case:
    """A generated dataset and whether this project's rules call it well-formed."""

    fmt: str  # native | d4rl | minari
    lengths: list[int]
    obs_width: int
    obs_dtype: str
    act_width: int
    act_dtype: str
    missing: str = ""  # "", observations, actions
    extra: int = -1  # the width of one more per-step key (-1: none)
    negative_actions: bool = False  # integer actions with an index below 0
    bad_value: str = ""  # "", nan, inf (in the observations)
    boundaries: str = "episodes"  # d4rl: episodes | none | every; native: episodes | rows | starts;
    # minari: episodes | no_final (T observations for T actions)
    problems: list[str] = field(default_factory=list)

    @property
    def valid(self) -> bool:
        return not self.problems


ASPECTS = ("lengths", "obs_width", "obs_dtype", "act_width", "act_dtype", "missing", "bad_value", "boundaries",
           "extra", "negative_actions")


@st.composite
def cases(draw) -> Case:
    """A well-formed dataset with up to two aspects drawn from their malformed values (a drawn
    value may still be a good one: the rules below decide)."""
    fmt = draw(st.sampled_from(["native", "d4rl", "minari"]))
    broken = draw(st.sets(st.sampled_from(ASPECTS), max_size=2))

    def pick(aspect, good, anything):
        return draw(anything if aspect in broken else good)

    c = Case(fmt=fmt,
             lengths=pick("lengths", st.lists(st.integers(3, 6), min_size=1, max_size=4),
                          st.lists(st.integers(0, 5), min_size=0, max_size=4)),
             obs_width=pick("obs_width", st.integers(1, 3), st.integers(0, 3)),
             obs_dtype=pick("obs_dtype", st.sampled_from(FLOATS), st.sampled_from(DTYPES)),
             act_width=pick("act_width", st.integers(1, 2), st.integers(0, 2)),
             act_dtype=pick("act_dtype", st.sampled_from(FLOATS), st.sampled_from(DTYPES)),
             missing=pick("missing", st.just(""), st.sampled_from(["observations", "actions"])),
             extra=pick("extra", st.sampled_from([-1, 2]), st.integers(0, 2)),
             negative_actions=pick("negative_actions", st.just(False), st.booleans()),
             bad_value=pick("bad_value", st.just(""), st.sampled_from(["nan", "inf"])),
             boundaries=pick("boundaries", st.just("episodes"),
                             st.sampled_from({"d4rl": ["none", "every"], "native": ["rows", "starts"],
                                              "minari": ["no_final"]}[fmt])))
    p = c.problems
    if c.missing:
        p.append(f"no {c.missing}")
    steps = sum(c.lengths)
    if fmt in ("native", "minari"):
        if not c.lengths:
            p.append("no episodes")
        elif min(c.lengths) == 0:
            p.append("an empty episode")
        if c.boundaries in ("rows", "starts") and c.lengths:
            p.append(f"episode index: {c.boundaries}")
        if c.boundaries == "no_final" and c.lengths and c.missing != "observations":
            p.append("as many observations as actions")
    else:  # d4rl: episodes come from the flags; rows without any are one open episode
        if steps == 0:
            p.append("no steps")
    if c.obs_width == 0 and c.missing != "observations":
        p.append("zero-width observations")
    if c.act_width == 0 and c.missing != "actions":
        p.append("zero-width actions")
    if c.obs_dtype not in FLOATS and c.missing != "observations":
        p.append("observations not floating point")
    if c.act_dtype == "bool" and c.missing != "actions":
        p.append("boolean actions")
    if c.act_dtype.startswith("int") and c.act_width > 1 and c.missing != "actions":
        p.append("integer actions of more than one index per step")
    if c.act_dtype.startswith("int") and c.negative_actions and c.act_width and steps and c.missing != "actions":
        p.append("a negative discrete action")
    if c.extra == 0:
        p.append("a zero-width extra key")
    if c.bad_value and c.missing != "observations" and c.obs_dtype in FLOATS and steps and c.obs_width:
        p.append(f"{c.bad_value} in the observations")
    return c


def _array(rng, n: int, width: int, dtype: str, low: int = -2) -> np.ndarray:
    if dtype == "bool":
        return rng.random((n, width)) < 0.5
    if dtype.startswith("int"):
        return rng.integers(low, 3, (n, width)).astype(dtype)
    return rng.uniform(-1, 1, (n, width)).astype(dtype)


def _space(width: int, dtype: str) -> str:
    """A Box space as Minari's metadata serialises it."""
    kind = "float32" if dtype in FLOATS else dtype
    if dtype == "bool":
        return json.dumps({"type": "MultiBinary", "n": [width]})
    return json.dumps({"type": "Box", "dtype": kind, "shape": [width], "low": [-1e6] * width, "high": [1e6] * width})


def write_minari(case: Case, arrays: dict[str, np.ndarray], folder: Path) -> Path:
    """The case as a Minari dataset folder: per episode, ``T + 1`` observations (the final one after
    the last action; ``T`` with ``boundaries: no_final``), the actions and the flags; the extra key an
    ``infos`` entry of ``T + 1`` rows."""
    root, rng = folder / "minari_case", np.random.default_rng(1)
    (root / "data").mkdir(parents=True)
    with h5py.File(root / "data" / "main_data.hdf5", "w") as f:
        lo = 0
        for i, t in enumerate(case.lengths):
            g = f.create_group(f"episode_{i}")
            g.attrs["id"], g.attrs["total_steps"] = i, t
            for k, a in arrays.items():
                if k == "observations":
                    final = rng.uniform(-1, 1, (1, a.shape[1])).astype(a.dtype)
                    g[k] = a[lo:lo + t] if case.boundaries == "no_final" else np.concatenate([a[lo:lo + t], final])
                elif k == "actions":
                    g[k] = a[lo:lo + t]
                else:  # the extra key: an info, recorded at reset and after every step
                    g.create_group("infos")["extra"] = rng.standard_normal((t + 1, a.shape[1])).astype(np.float32)
            g["rewards"] = np.zeros(t)
            g["terminations"] = np.zeros(t, bool)
            g["truncations"] = np.eye(1, t, t - 1, dtype=bool)[0] if t else np.zeros(0, bool)
            lo += t
    meta = {"total_episodes": len(case.lengths), "total_steps": int(sum(case.lengths)), "data_format": "hdf5",
            "observation_space": _space(case.obs_width, case.obs_dtype),
            "action_space": _space(case.act_width, case.act_dtype), "dataset_id": "fuzz/case-v0",
            "author": ["nbdi tests"], "algorithm_name": "fuzz", "minari_version": "0.5.4", "dataset_size": 0.0}
    (root / "data" / "metadata.json").write_text(json.dumps(meta))
    return root


def write(case: Case, folder: Path) -> Path:
    rng = np.random.default_rng(0)
    n = sum(case.lengths)
    # integer actions are discrete indices 0, 1, 2 (one below 0 where the case asks for it)
    obs, act = _array(rng, n, case.obs_width, case.obs_dtype), _array(rng, n, case.act_width, case.act_dtype, 0)
    if case.negative_actions and act.dtype.kind == "i" and act.size:
        act[0, 0] = -1
    if case.bad_value and n and case.obs_width and case.obs_dtype in FLOATS:
        obs[n // 2, 0] = np.nan if case.bad_value == "nan" else np.inf
    arrays = {"observations": obs, "actions": act}
    if case.extra >= 0:
        arrays["extra"] = rng.standard_normal((n, case.extra)).astype(np.float32)
    arrays.pop(case.missing, None)
    if case.fmt == "minari":
        return write_minari(case, arrays, folder)
    if case.fmt == "d4rl":
        path = folder / "data.hdf5"
        ends = np.zeros(n, bool)
        if case.boundaries == "every":
            ends[:] = True
        elif case.boundaries == "episodes":
            lengths = np.asarray(case.lengths, np.int64)
            ends[np.cumsum(lengths)[lengths > 0] - 1] = True
        with h5py.File(path, "w") as f:
            for k, a in arrays.items():
                f[k] = a
            f["terminals"] = ends
            f["timeouts"] = np.zeros(n, bool)
            f["rewards"] = np.zeros(n, np.float32)
        return path
    path = folder / "data.h5"
    lengths = np.asarray(case.lengths, np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if len(lengths) else lengths
    if case.boundaries == "rows" and len(lengths):
        lengths = lengths.copy()
        lengths[-1] += 3  # the episodes claim more rows than the arrays hold
    if case.boundaries == "starts" and len(lengths):
        starts = starts + 1
    with h5py.File(path, "w") as f:
        f.attrs["nbdi_format"] = "trajectories"
        f.attrs["nbdi_format_version"] = 1
        f.attrs["attrs_json"] = json.dumps({})
        steps = f.create_group("steps")
        for k, a in arrays.items():
            steps[k] = a
        eps = f.create_group("episodes")
        eps["starts"] = starts
        eps["lengths"] = lengths
        eps.create_dataset("metadata", data=np.array(["{}"] * len(lengths), dtype=object),
                           dtype=h5py.string_dtype())
    return path


def one_error_line(err: str) -> list[str]:
    """stderr without the progress bars' lines."""
    return [ln for ln in err.replace("\r", "\n").splitlines()
            if ln.strip() and not any(bar in ln for bar in ("%|", "ep/s]", "it/s]", "step/s]", "batch/s]"))]


def run(argv: list[str], capsys) -> tuple[int, list[str]]:
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = int(exc.code)
    return rc, one_error_line(capsys.readouterr().err)


@pytest.fixture(scope="module")
def destination(tmp_path_factory) -> Path:
    """A good native file that every refused conversion must leave as it was."""
    rng = np.random.default_rng(1)
    eps = [{"observations": rng.standard_normal((6, 2)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (6, 1)).astype(np.float32)} for _ in range(3)]
    return save_dataset(TrajectoryDataset.from_episodes(eps), tmp_path_factory.mktemp("dst") / "good.h5")


@seed(20261225)
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=cases())
def test_every_reading_command_exits_0_or_2_with_one_line(case, tmp_path_factory, destination, capsys):
    event("well-formed" if case.valid else "malformed")
    folder = tmp_path_factory.mktemp("case")
    src = write(case, folder)
    before = destination.read_bytes()
    plan = folder / "pipeline.yaml"  # a pipeline given the dataset: checked before it plans a stage
    plan.write_text(json.dumps({"out": str(folder / "p"), "data": str(src), "methods": ["spirl"],
                                "envs": ["nbdi/Maze20-v0"], "seeds": [0]}))
    commands = {"inspect": ["data", "inspect", src, "--json"],
                "pipeline": ["pipeline", plan, "--dry-run"],
                "convert": ["data", "convert", src, destination, "--force"],
                "sample": ["data", "sample", src, "--out", folder / "sample", "--batch-size", "4", "--length", "2",
                           "--batches", "2", "--overwrite"]}
    for name, argv in commands.items():
        rc, err = run(argv, capsys)
        assert rc in (0, 2), (name, case, rc, err)
        if rc == 2:
            assert len(err) == 1 and err[0].startswith("nbdi: error: ") and "Traceback" not in err[0], (name, err)
            assert destination.read_bytes() == before, (name, case)
        if name in ("inspect", "convert", "pipeline"):  # pure reading: the rules decide
            assert (rc == 0) == case.valid, (name, case.problems, rc, err)
        if name == "convert" and rc == 0:
            destination.write_bytes(before)  # the next case's destination is the good file again


TRAINING_EXAMPLES = max(1, EXAMPLES // 5)


@seed(20261226)
@settings(max_examples=TRAINING_EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=cases())
def test_every_training_command_exits_0_or_2_with_one_line(case, tmp_path_factory, capsys):
    """The stages that train on data, at a budget of a step or two: a malformed case is refused
    with one line (a well-formed one may still be refused, e.g. episodes shorter than a window)."""
    event("well-formed" if case.valid else "malformed")
    folder = tmp_path_factory.mktemp("train")
    src = write(case, folder)
    commands = {"novelty": ["novelty", "fit", "--data", src, "--out", folder / "nov", "--set", "steps=2",
                            "--set", "eval_every=2", "--set", "state_novelty_steps=0", "--set", "batch_size=4"],
                "skills": ["skills", "fit", "--data", src, "--mode", "spirl", "--epochs", "1", "--max-skill-length",
                           "2", "--set", "steps_per_epoch=1", "--set", "batch_size=4", "--set", "val_segments=4",
                           "--out", folder / "sk"],
                "offline": ["offline", "fit", "--data", src, "--algo", "bc", "--out", folder / "off", "--set",
                            "steps=2", "--set", "eval_every=2", "--set", "batch_size=4"]}
    for name, argv in commands.items():
        rc, err = run(argv, capsys)
        assert rc in (0, 2), (name, case, rc, err)
        if rc == 2:
            assert len(err) == 1 and err[0].startswith("nbdi: error: ") and "Traceback" not in err[0], (name, err)
        if not case.valid:
            assert rc == 2, (name, case.problems, err)
