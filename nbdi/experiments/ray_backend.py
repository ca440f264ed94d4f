"""The pipeline's stages as Ray tasks (``nbdi pipeline CONFIG --backend ray``; docs/scale-out.md).

Every stage is one Ray task that asks for ``cpus_per_stage`` CPUs and runs the stage's ``nbdi``
command as a subprocess on the node Ray gives it, with that many torch threads. A stage is
submitted as soon as the stages it reads from have finished, so Ray's scheduler, not a fixed
``parallel``, decides how many run at once. The reuse and resume rules are the local backend's
(:mod:`nbdi.experiments.pipeline`): a finished stage is skipped, an interrupted one continues
with ``--resume``. A stage that fails (or whose node dies) is retried ``retries`` times, each
retry continuing from its checkpoint; after that it is reported with its log's tail, the stages
downstream of it are skipped, and every independent stage goes on.

Stages talk through run folders. By default every node must see the pipeline's folder at the
same path (a shared file system); this is checked on every node before anything runs. With
``sync``, for a cluster without shared storage, each task receives its inputs (the files its
command names) packed from the driver, runs in a scratch folder, and sends its outputs and log
back, finished or not, so that a retry elsewhere resumes from them.
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from ..checkpoints import TRUST_ENV, trusted
from ..config import positive, require, require_ranges
from ..io import write_json_atomic
from .progress import LiveLines, stage_line
from .stages import Stage, _command, _record_path, out_args, stage_log, stage_record

# the argv flags whose values are files or folders a stage reads or writes
PATH_FLAGS = ("--data", "--labels", "--model", "--skills", "--out", "--config")
REPORT_EVERY_S = 2.0


@dataclass
class RayOptions:
    address: Optional[str] = None  # a running cluster (``auto``, ``HOST:PORT``); None: a local Ray instance
    cpus_per_stage: float = 1.0  # CPUs each stage asks for; also its torch threads
    sync: bool = False  # ship inputs and outputs instead of sharing a file system
    retries: int = 1  # further attempts of a failed stage, each continuing from its checkpoint
    num_cpus: Optional[int] = None  # a local instance's CPUs (None: all of this machine's)

    def __post_init__(self) -> None:
        require(positive(self.cpus_per_stage), "--cpus-per-stage", "a positive number", self.cpus_per_stage)
        require_ranges(self, at_least_zero=("retries",))


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs Ray: pip install 'nbdi[ray]' (or pip install 'ray>=2.6')") from None
    return ray


def connect(opts: RayOptions) -> tuple[Any, bool]:
    """Ray, initialised: the running instance if this process has one, else ``opts.address``,
    else a new local instance. Returns ``(ray, started)``: whether this call started it."""
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if trusted():  # nbdi --trust-checkpoint reaches the stages on every node
        kwargs["runtime_env"] = {"env_vars": {TRUST_ENV: "1"}}
    if opts.address:
        ray.init(address=opts.address, **kwargs)
    else:
        ray.init(num_cpus=opts.num_cpus, **kwargs)
    return ray, True


# ---------------------------------------------------------------------- files between nodes
def _path_args(argv: list[str]) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a in PATH_FLAGS]


def pack(paths: list[str], root: Path) -> bytes:
    """The files and folders at ``paths`` (relative to ``root``; missing ones skipped) as a tar."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for p in dict.fromkeys(paths):
            if (root / p).exists():
                tar.add(root / p, arcname=p)
    return buf.getvalue()


def unpack(blob: bytes, root: Path) -> list[str]:
    """Unpack a :func:`pack` tar under ``root``; each top-level path it holds replaces the one
    there (extracted beside it first, then renamed in). Returns the replaced paths."""
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root, prefix=".nbdi-sync-") as tmp:
        with tarfile.open(fileobj=io.BytesIO(blob), mode="r") as tar:
            names = tar.getnames()
            tar.extractall(tmp, filter="data")
        tops = [n for n in names if not any(n.startswith(o + "/") for o in names if o != n)]
        for name in tops:
            src, dst = Path(tmp) / name, root / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            if dst.is_dir() and not dst.is_symlink():
                old = Path(tmp) / f".old-{uuid.uuid4().hex}"
                dst.rename(old)
            os.replace(src, dst)
    return tops


def _relative_path(path: str, root: Path) -> str:
    """``path`` relative to ``root`` (a scratch folder mirrors ``root``); an error outside it."""
    if not Path(path).is_absolute():
        return path
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        raise ValueError(f"--sync: {path} is outside {root}; with --sync every file a stage reads or writes "
                         "must lie under the current folder") from None


def _relative(argv: list[str], root: Path) -> list[str]:
    """The command line with its path arguments made relative to ``root``."""
    return [_relative_path(a, root) if i > 0 and argv[i - 1] in PATH_FLAGS else a for i, a in enumerate(argv)]


# ---------------------------------------------------------------------- the task
def _node_name() -> str:
    import socket

    return socket.gethostname()


def stage_task(name: str, argv: list[str], cwd: str, log_rel: str, run_rel: Optional[str], board: Any,
               bundle: Optional[bytes], returned: list[str]) -> dict:
    """Run one stage's command on this node: in ``cwd`` (a shared file system), or, with a
    ``bundle`` (``--sync``), in a scratch folder where the bundle's inputs are unpacked, sending
    back ``returned`` (its outputs and log) packed. ``board``: the progress actor."""
    scratch = None
    if bundle is not None:
        scratch = Path(tempfile.mkdtemp(prefix="nbdi-stage-"))
        unpack(bundle, scratch)
        workdir = scratch
    else:
        workdir = Path(cwd)
        if not workdir.is_dir():
            return {"returncode": None, "error": f"{cwd} is not visible on node {_node_name()}",
                    "node": _node_name(), "seconds": 0.0, "stdout": "", "tail": ""}
    log = workdir / log_rel
    log.parent.mkdir(parents=True, exist_ok=True)
    run = workdir / run_rel if run_rel else None
    t0 = time.time()
    stop = threading.Event()

    def report() -> None:
        while not stop.wait(REPORT_EVERY_S):
            board.report.remote(name, stage_line(log, run))

    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "nbdi", *argv], cwd=workdir, stdout=subprocess.PIPE,
                                stderr=err, text=True)
        reporter = threading.Thread(target=report, daemon=True)
        reporter.start()
        try:
            stdout, _ = proc.communicate()
        except KeyboardInterrupt:  # ray.cancel: the stage stops as on Ctrl-C and can resume
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
            raise
        finally:
            stop.set()
    result = {"returncode": proc.returncode, "stdout": stdout, "node": _node_name(),
              "seconds": time.time() - t0, "tail": log.read_text(errors="replace")[-1500:]}
    if scratch is not None:
        result["files"] = pack(returned, scratch)
        shutil.rmtree(scratch, ignore_errors=True)
    return result


def _sees(path: str, token: str) -> tuple[bool, str]:
    try:
        ok = Path(path).read_text() == token
    except OSError as exc:
        return False, f"{type(exc).__name__}: {exc}"
    return ok, "" if ok else "a different file at that path"


class _Board:
    """The running stages' progress lines (a Ray actor: tasks report, the driver reads)."""

    def __init__(self) -> None:
        self.lines: dict[str, str] = {}

    def report(self, name: str, line: str) -> None:
        self.lines[name] = line

    def drop(self, name: str) -> None:
        self.lines.pop(name, None)

    def snapshot(self) -> dict[str, str]:
        return dict(self.lines)


def check_shared_folder(ray: Any, out: Path) -> None:
    """Every alive node reads a token the driver wrote into ``out``, at the same path: else a
    clear error naming the nodes that cannot see it (and ``--sync`` as the way out)."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    out.mkdir(parents=True, exist_ok=True)
    token_path = (out / f".nbdi-ray-check-{uuid.uuid4().hex}").resolve()
    token = uuid.uuid4().hex
    token_path.write_text(token)
    try:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        sees = ray.remote(_sees)
        refs = [sees.options(num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
                .remote(str(token_path), token) for n in nodes]
        answers = ray.get(refs, timeout=120)
    finally:
        token_path.unlink(missing_ok=True)
    blind = [f"{n.get('NodeManagerAddress', n['NodeID'])} ({why})" for n, (ok, why) in zip(nodes, answers) if not ok]
    if blind:
        raise RuntimeError(f"--backend ray: {len(blind)} of {len(nodes)} nodes cannot see the run folder "
                           f"{token_path.parent}: {'; '.join(blind)}. Mount a shared file system at the same path "
                           "on every node, or pass --sync to ship each stage's files to its node and back")


# ---------------------------------------------------------------------- the driver
def _downstream(name: str, stages: list[Stage]) -> set[str]:
    below, grew = {name}, True
    while grew:
        grew = False
        for st in stages:
            if st.name not in below and any(d in below for d in st.deps):
                below.add(st.name)
                grew = True
    return below - {name}


def run_on_ray(out: Path, stages: list[Stage], pending: list[Stage], done: set[str], opts: RayOptions,
               echo: Callable[[str], None], live: Optional[LiveLines] = None) -> dict:
    """Run ``pending`` (the stages not reused; ``done``: those reused) as Ray tasks. Returns
    ``{"ran": {stage: seconds}, "failed": {stage: {...}}, "table": [rows]}``; the table has
    every stage with its node, wall time, attempts and status."""
    ray, started = connect(opts)
    live = live or LiveLines()
    root = Path.cwd()
    if not opts.sync:
        check_shared_folder(ray, out)
    board = ray.remote(num_cpus=0)(_Board).remote()
    task = ray.remote(stage_task)
    threads = max(1, int(opts.cpus_per_stage))
    by_name = {st.name: st for st in stages}
    attempts: dict[str, int] = {}
    running: dict[Any, tuple[Stage, float, list[str]]] = {}
    ran: dict[str, float] = {}
    failed: dict[str, dict] = {}
    skipped: dict[str, str] = {}
    nodes: dict[str, str] = {}
    waiting = list(pending)

    def message(text: str) -> None:
        live.clear()
        echo(text)

    def submit(st: Stage) -> None:
        attempts[st.name] = attempts.get(st.name, 0) + 1
        argv = _command(out, st, threads)
        for p in _path_args(argv):  # a file output's folder (e.g. labels.h5) exists before it runs
            Path(p).parent.mkdir(parents=True, exist_ok=True)
        log_rel, run_rel = str(stage_log(out, st)), next(iter(out_args(argv)), None)
        bundle, returned, cmd = None, [], argv
        if opts.sync:
            cmd = _relative(argv, root)
            log_rel = _relative_path(log_rel, root)
            run_rel = _relative_path(run_rel, root) if run_rel else None
            bundle = pack(_path_args(cmd), root)
            returned = [*out_args(cmd), log_rel]
        ref = task.options(num_cpus=opts.cpus_per_stage, max_retries=0).remote(
            st.name, cmd, str(root), log_rel, run_rel, board, bundle, returned)
        running[ref] = (st, time.time(), argv)
        again = f" (attempt {attempts[st.name]}, continuing)" if attempts[st.name] > 1 else ""
        message(f"submit {st.name}{again}: nbdi {' '.join(argv)}")

    try:
        while waiting or running:
            for st in [s for s in waiting if all(d in done for d in s.deps)]:
                waiting.remove(st)
                submit(st)
            if not running:
                break
            finished, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
            live.update(ray.get(board.snapshot.remote()))
            for ref in finished:
                st, t_start, argv = running.pop(ref)
                board.drop.remote(st.name)
                try:
                    res = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker or its node died
                    res = {"returncode": None, "error": f"{type(exc).__name__}: {exc}"[:800], "node": "?",
                           "seconds": time.time() - t_start, "stdout": "", "tail": ""}
                if res.get("files"):
                    unpack(res.pop("files"), root)
                nodes[st.name] = res.get("node", "?")
                if res["returncode"] == 0:
                    rec = stage_record(st, argv, res["stdout"], res["seconds"], node=res["node"],
                                       attempts=attempts[st.name])
                    write_json_atomic(_record_path(out, st), rec)
                    done.add(st.name)
                    ran[st.name] = rec["seconds"]
                    message(f"done   {st.name} on {res['node']} ({rec['seconds']:.0f} s)")
                    continue
                why = res.get("error") or f"exit {res['returncode']}"
                if attempts[st.name] <= opts.retries:
                    message(f"failed {st.name} on {res.get('node', '?')} ({why}); retrying")
                    submit(st)
                    continue
                log = stage_log(out, st)
                failed[st.name] = {"error": why, "log": str(log), "node": res.get("node", "?"),
                                   "attempts": attempts[st.name], "tail": res.get("tail", "")}
                message(f"FAILED {st.name} after {attempts[st.name]} attempts ({why}); see {log}:\n"
                        f"{res.get('tail', '')[-800:]}")
                for below in sorted(_downstream(st.name, stages)):
                    if below in {s.name for s in waiting}:
                        waiting.remove(by_name[below])
                        skipped[below] = st.name
                        message(f"skip   {below} (its input {st.name} failed)")
    except KeyboardInterrupt:
        for ref in running:
            ray.cancel(ref)
        raise
    finally:
        live.clear()
        if started:
            ray.shutdown()
    table = []
    for st in stages:
        if st.name in ran:
            status = "ran"
        elif st.name in failed:
            status = "failed"
        elif st.name in skipped:
            status = f"skipped ({skipped[st.name]} failed)"
        else:
            status = "reused"
        table.append({"stage": st.name, "node": nodes.get(st.name, ""), "seconds": ran.get(st.name),
                      "attempts": attempts.get(st.name, 0), "status": status})
    echo(format_table(table))
    return {"ran": ran, "failed": failed, "table": table}


def format_table(rows: list[dict]) -> str:
    """The end-of-run summary: stage, node, wall time, attempts, status."""
    head = ("stage", "node", "wall time", "attempts", "status")
    cells = [(r["stage"], r["node"] or "-", f"{r['seconds']:.0f} s" if r["seconds"] is not None else "-",
              str(r["attempts"]) if r["attempts"] else "-", r["status"]) for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(head)]
    line = lambda c: "  ".join(x.ljust(w) for x, w in zip(c, widths)).rstrip()  # noqa: E731
    return "\n".join([line(head), line(tuple("-" * w for w in widths)), *map(line, cells)])
