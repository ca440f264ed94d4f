"""``nbdi pipeline CONFIG``: collect -> novelty -> label -> skills -> rl, for several methods and
seeds, reusing every stage whose outputs exist and are valid.

Each stage is one ``nbdi`` command run as a subprocess, with its config in
``OUT/configs/STAGE.yaml`` and its log in ``OUT/logs/STAGE.log``. When a stage finishes, its
JSON summary and the exact command go to ``OUT/stages/STAGE.json``. A stage is *reused* when that
record exists, its command and config are unchanged, its outputs exist and every stage it reads
from is reused too. A stage that was interrupted (outputs exist, no record) is continued with
``--resume`` where the command supports it (novelty, skills, rl); one that finished before but
must run again is redone from scratch. Stages whose inputs are ready run in parallel, up to
``parallel`` at a time; concurrent torch stages get one thread each (two torch processes that
each use every core slow each other down many times over).

Layout::

    OUT/data.h5  OUT/novelty/  OUT/novelty/labels.h5  OUT/skills_{nbdi,spirl}/
    OUT/rl/{method}_{env}_s{seed}/  OUT/report/   (``nbdi report`` on the rl runs at the end)
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import yaml

from ..config import to_dict
from ..defaults import DECISION_PERCENTILE
from ..io import json_line, write_json_atomic, write_text_atomic

COLLECTORS = ("maze", "kitchen", "stacking")


@dataclass
class PipelineConfig:
    out: str = "runs/pipeline"
    data: str = ""  # an existing dataset (any supported format) instead of collecting one
    collector: str = "maze"  # `nbdi collect COLLECTOR`: maze | kitchen | stacking
    collect: dict[str, Any] = field(default_factory=dict)  # its config values
    novelty: dict[str, Any] = field(default_factory=dict)  # `nbdi novelty fit` config values
    label_percentile: float = DECISION_PERCENTILE
    skills: dict[str, Any] = field(default_factory=dict)  # `nbdi skills fit`, both modes
    skills_nbdi: dict[str, Any] = field(default_factory=dict)  # nbdi mode only
    skills_spirl: dict[str, Any] = field(default_factory=dict)  # spirl mode only
    envs: list[str] = field(default_factory=lambda: ["nbdi/Maze40-v0"])
    rl: dict[str, Any] = field(default_factory=dict)  # `nbdi rl` config values, every method
    rl_sac: dict[str, Any] = field(default_factory=dict)
    rl_spirl: dict[str, Any] = field(default_factory=dict)
    rl_nbdi: dict[str, Any] = field(default_factory=dict)
    methods: list[str] = field(default_factory=lambda: ["nbdi", "spirl", "sac"])
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    parallel: int = 2
    report: bool = True


@dataclass
class Stage:
    name: str
    argv: list[str]
    config: Optional[dict]  # written to OUT/configs/NAME.yaml and passed as --config
    outputs: list[Path]
    deps: list[str]
    resumable: bool
    torch: bool  # uses torch (one thread when run beside others)


def _deep_merge(*dicts: dict) -> dict:
    out: dict = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _env_slug(env: str) -> str:
    return env.split("/")[-1].replace("-", "_").lower()


def _stage_config_class(name: str, cfg: PipelineConfig) -> type:
    """The typed config a stage's section must fit (imported here: they pull in torch)."""
    if name == "collect":
        if cfg.collector == "kitchen":
            from ..collect.kitchen import KitchenCollectConfig

            return KitchenCollectConfig
        if cfg.collector == "stacking":
            from ..collect.stacking import StackingCollectConfig

            return StackingCollectConfig
        from ..collect.maze import MazeCollectConfig

        return MazeCollectConfig
    if name == "novelty":
        from ..novelty.train import NoveltyFitConfig

        return NoveltyFitConfig
    if name.startswith("skills_"):
        from ..skills.train import SkillFitConfig

        return SkillFitConfig
    from ..rl.train import RLConfig

    return RLConfig


def check_stage_configs(cfg: PipelineConfig, stages: list[Stage]) -> None:
    """Every stage's config section builds its typed config (known keys, types, ranges), before
    any stage runs: a typo in ``rl:`` fails at once, not after the collect stage."""
    from ..config import ConfigError, from_dict

    for st in stages:
        if not st.config:
            continue
        cls = _stage_config_class(st.name, cfg)
        try:
            from_dict(cls, st.config)  # unset keys keep the config's defaults
        except ConfigError as exc:
            kind = st.name.split("_")[0]
            sections = f"'{kind}' + '{kind}_{st.name.split('_')[1]}'" if kind in ("rl", "skills") else f"'{kind}'"
            raise ConfigError(f"pipeline: {sections} (stage {st.name}): {exc}") from None


def plan(cfg: PipelineConfig) -> list[Stage]:
    out = Path(cfg.out)
    stages: list[Stage] = []
    for key in ("methods", "seeds", "envs"):
        if not getattr(cfg, key):
            raise ValueError(f"pipeline: '{key}' is empty; list at least one")
    bad = set(cfg.methods) - {"sac", "spirl", "nbdi"}
    if bad:
        raise ValueError(f"pipeline: unknown method(s) {sorted(bad)}; known: nbdi, spirl, sac")
    skill_methods = [m for m in cfg.methods if m != "sac"]
    if cfg.data:
        data = Path(cfg.data)
        if not data.exists() and not str(data).startswith("minari:"):
            raise ValueError(f"pipeline: data {data} not found")
        data_dep: list[str] = []
    else:
        data = out / "data.h5"
        if cfg.collector not in COLLECTORS:
            raise ValueError(f"pipeline: unknown collector '{cfg.collector}'; known: {', '.join(COLLECTORS)}")
        data_dep = []
        if skill_methods:  # flat SAC learns from the task alone: no demonstrations to collect
            stages.append(Stage("collect", ["collect", cfg.collector, "--out", str(data), "--json"], cfg.collect,
                                [data], [], False, False))
            data_dep = ["collect"]
    if "nbdi" in skill_methods:
        stages.append(Stage("novelty", ["novelty", "fit", "--data", str(data), "--out", str(out / "novelty")],
                            cfg.novelty, [out / "novelty" / "checkpoints" / "best.pt"], data_dep, True, True))
        labels = out / "novelty" / "labels.h5"
        stages.append(Stage("label", ["novelty", "label", "--model", str(out / "novelty"), "--data", str(data),
                                      "--percentile", str(cfg.label_percentile), "--out", str(labels), "--json"],
                            None, [labels], ["novelty"], False, True))
    for m in skill_methods:
        argv = ["skills", "fit", "--data", str(data), "--mode", m, "--out", str(out / f"skills_{m}")]
        deps = list(data_dep)
        if m == "nbdi":
            argv += ["--labels", str(out / "novelty" / "labels.h5")]
            deps = ["label"]
        stages.append(Stage(f"skills_{m}", argv, _deep_merge(cfg.skills, getattr(cfg, f"skills_{m}")),
                            [out / f"skills_{m}" / "checkpoints" / "best.pt"], deps, True, True))
    for env in cfg.envs:  # seed-major, so that an interrupted pipeline has every method's first seeds
        for seed in cfg.seeds:
            for m in cfg.methods:
                run = out / "rl" / f"{m}_{_env_slug(env)}_s{seed}"
                argv = ["rl", "--env", env, "--method", m, "--seed", str(seed), "--out", str(run)]
                deps = []
                if m != "sac":
                    argv += ["--skills", str(out / f"skills_{m}")]
                    deps = [f"skills_{m}"]
                stages.append(Stage(f"rl_{m}_{_env_slug(env)}_s{seed}", argv,
                                    _deep_merge(cfg.rl, getattr(cfg, f"rl_{m}")), [run / "checkpoints" / "policy.pt"],
                                    deps, True, True))
    check_stage_configs(cfg, stages)
    return stages


def _record_path(out: Path, st: Stage) -> Path:
    return out / "stages" / f"{st.name}.json"


def is_done(out: Path, st: Stage) -> bool:
    rec = _record_path(out, st)
    if not rec.exists():
        return False
    try:
        r = json.loads(rec.read_text())
    except json.JSONDecodeError:
        return False
    return r.get("argv") == st.argv and r.get("config") == st.config and all(p.exists() for p in st.outputs)


def _command(out: Path, st: Stage, threads_one: bool) -> list[str]:
    argv = list(st.argv)
    config = dict(st.config or {})
    if threads_one and st.torch and st.name != "label":
        config["threads"] = 1
    if config:
        path = out / "configs" / f"{st.name}.yaml"
        write_text_atomic(path, yaml.safe_dump(config, sort_keys=False))
        argv += ["--config", str(path)]
    started = any(p.exists() for p in st.outputs) or any(
        (Path(a) / "config.yaml").exists() for a in _out_args(st))
    # a stage that runs although it finished before (its command, config or an input changed)
    # is redone from scratch; one that never finished continues
    finished_before = _record_path(out, st).exists()
    if st.resumable and started and not finished_before:
        argv.append("--resume")
    elif st.name == "collect":
        argv.append("--overwrite")
    elif st.resumable:
        argv.append("--overwrite")
    return argv


def _out_args(st: Stage) -> list[str]:
    return [st.argv[i + 1] for i, a in enumerate(st.argv[:-1]) if a == "--out"]


class _StageProcesses:
    """The stage subprocesses running now, so that an interrupt of the pipeline reaches them: each
    gets the same signal, checkpoints nothing partial and stops, and the pipeline stops after them
    (a rerun resumes them). Without this the pool would wait for every running stage to finish."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: dict[str, subprocess.Popen] = {}
        self.stopping = False

    def start(self, name: str, argv: list[str], err) -> subprocess.Popen:
        with self._lock:
            if self.stopping:
                raise KeyboardInterrupt(f"stage {name} not started: the pipeline is stopping")
            proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True)
            self._procs[name] = proc
        return proc

    def finished(self, name: str) -> None:
        with self._lock:
            self._procs.pop(name, None)

    def stop_all(self, signum: int, grace_s: float = 10.0) -> None:
        with self._lock:
            self.stopping = True
            procs = list(self._procs.values())
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signum)
        deadline = time.time() + grace_s
        for proc in procs:
            try:
                proc.wait(timeout=max(0.0, deadline - time.time()))
            except subprocess.TimeoutExpired:
                proc.kill()


def _run_stage(out: Path, st: Stage, argv: list[str], procs: _StageProcesses) -> dict:
    log = out / "logs" / f"{st.name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    _record_path(out, st).unlink(missing_ok=True)  # until it finishes, the stage counts as interrupted
    t0 = time.time()
    with open(log, "w") as err:
        proc = procs.start(st.name, [sys.executable, "-m", "nbdi", *argv], err)
        try:
            stdout, _ = proc.communicate()
        finally:
            procs.finished(st.name)
    if procs.stopping:
        raise KeyboardInterrupt(f"stage {st.name} stopped by the interrupt")
    if proc.returncode != 0:
        tail = log.read_text()[-1500:]
        raise RuntimeError(f"stage {st.name} failed (exit {proc.returncode}); see {log}:\n{tail}")
    summary: Any = None
    for line in reversed(stdout.strip().splitlines()):
        try:
            summary = json.loads(line)
            break
        except json.JSONDecodeError:
            continue
    rec = {"argv": st.argv, "config": st.config, "command": "nbdi " + " ".join(argv), "summary": summary,
           "seconds": round(time.time() - t0, 1)}
    write_json_atomic(_record_path(out, st), rec)
    return rec


def _schedule(out: Path, cfg: PipelineConfig, pending: list, running: dict, done: set, ran: dict, pool,
              procs: _StageProcesses, echo: Callable[[str], None]) -> None:
    """Start every stage whose inputs are ready, up to ``cfg.parallel`` at a time, until all ran."""
    while pending or running:
        ready = [st for st in pending if all(d in done for d in st.deps)]
        while ready and len(running) < max(1, cfg.parallel):
            st = ready.pop(0)
            pending.remove(st)
            # with stages side by side, each torch stage gets one thread
            threads_one = cfg.parallel > 1
            argv = _command(out, st, threads_one)
            echo(f"start  {st.name}: nbdi {' '.join(argv)}")
            running[pool.submit(_run_stage, out, st, argv, procs)] = st
        if not running:
            missing = sorted({d for st in pending for d in st.deps} - done)
            raise RuntimeError(f"pipeline: stages wait on {missing}, which cannot run")
        finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
        for fut in finished:
            st = running.pop(fut)
            rec = fut.result()  # a failed stage stops the pipeline with its log's tail
            done.add(st.name)
            ran[st.name] = rec["seconds"]
            echo(f"done   {st.name} ({rec['seconds']:.0f} s)")


def run_pipeline(cfg: PipelineConfig, *, dry_run: bool = False, echo: Callable[[str], None] = print) -> dict:
    out = Path(cfg.out)
    stages = plan(cfg)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "pipeline.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
    # reused: finished with the same command and config, and every input stage reused too (a
    # stage downstream of one that runs again runs again); plan order lists inputs first
    done: set[str] = set()
    for st in stages:
        if is_done(out, st) and all(d in done for d in st.deps):
            done.add(st.name)
    for name in sorted(done):
        echo(f"reuse  {name}")
    pending = [st for st in stages if st.name not in done]
    if dry_run:
        for st in pending:
            echo(f"would run  {st.name}: nbdi {' '.join(st.argv)}")
        return {"reused": sorted(done), "to_run": [st.name for st in pending]}
    t0 = time.time()
    ran: dict[str, float] = {}
    running: dict = {}
    procs = _StageProcesses()
    with ThreadPoolExecutor(max_workers=max(1, cfg.parallel)) as pool:
        try:
            _schedule(out, cfg, pending, running, done, ran, pool, procs, echo)
        except KeyboardInterrupt:
            from .. import interrupts

            procs.stop_all(interrupts.received() or signal.SIGINT)
            raise
    summary = {"out": str(out), "ran": ran, "reused": sorted(set(done) - set(ran)),
               "seconds": round(time.time() - t0, 1)}
    if cfg.report:
        from .report import write_report

        rl_runs = sorted(p.parent.parent for p in (out / "rl").glob("*/checkpoints/policy.pt"))
        if rl_runs:
            summary["report"] = write_report(rl_runs, out / "report")
    write_json_atomic(out / "pipeline_summary.json", summary)
    return summary


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pipeline", help="run collect -> novelty -> label -> skills -> rl for methods x seeds",
                       description="Run the whole NBDI pipeline from one YAML config (see "
                                   "configs/maze_results.yaml): collect demonstrations, fit the novelty "
                                   "module, label decision points, fit NBDI and SPiRL skill models, and train "
                                   "every method x seed x environment with `nbdi rl`, then `nbdi report`. "
                                   "Stages whose outputs exist and whose command is unchanged are reused; "
                                   "interrupted ones continue; independent stages run in parallel.")
    p.add_argument("config", metavar="CONFIG", help="pipeline YAML")
    p.add_argument("--out", metavar="DIR", help="output folder (overrides the config's out)")
    p.add_argument("--dry-run", action="store_true", help="list the stages that would run, run nothing")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set parallel=1 (repeatable)")
    p.set_defaults(func=cmd_pipeline)


def cmd_pipeline(args: argparse.Namespace) -> int:
    from ..config import ConfigError, load_config

    try:
        content = yaml.safe_load(Path(args.config).read_text())
    except (OSError, yaml.YAMLError):
        content = None  # load_config names the problem
    else:
        if not content:
            raise ConfigError(f"{args.config}: an empty pipeline config; give at least its stages' sections "
                              "(see configs/maze_results.yaml)")
    overrides = list(args.overrides) + ([f"out={args.out}"] if args.out else [])
    cfg = load_config(PipelineConfig, args.config, overrides)
    summary = run_pipeline(cfg, dry_run=args.dry_run, echo=lambda m: print(m, file=sys.stderr))
    print(json_line(summary))
    return 0
