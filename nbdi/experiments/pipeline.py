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
each use every core slow each other down many times over). One pipeline runs in a folder at a
time (it holds ``OUT/.pipeline.lock``; a second is refused), and each stage holds its run folder.

Layout::

    OUT/data.h5  OUT/novelty/  OUT/novelty/labels.h5  OUT/skills_{nbdi,spirl}_s{seed}/ (one fit per seed;
    seed_scope: rl, one OUT/skills_{nbdi,spirl}/ for all)
    OUT/rl/{method}_{env}_s{seed}/  OUT/report/   (``nbdi report`` on the rl runs at the end)
"""

from __future__ import annotations

import argparse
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

from ..config import require_choice, to_dict
from ..data import load_dataset, validate
from ..defaults import DECISION_PERCENTILE
from ..io import json_line, write_json_atomic, write_text_atomic
from ..methods import METHODS, Method, get_method
from ..runs import FolderLock
from .stages import Stage, StageFailed, _command, _record_path, reused_stages, select_stages, stage_log, stage_record

COLLECTORS = ("maze", "kitchen", "stacking")
PIPELINE_LOCK = ".pipeline.lock"  # OUT/.pipeline.lock: held while a pipeline runs there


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
    offline: dict[str, Any] = field(default_factory=dict)  # `nbdi offline fit` (bc-sac, iql-sac), both algos
    envs: list[str] = field(default_factory=lambda: ["nbdi/Maze40-v0"])
    rl: dict[str, Any] = field(default_factory=dict)  # `nbdi rl` config values, every method
    rl_sac: dict[str, Any] = field(default_factory=dict)
    rl_spirl: dict[str, Any] = field(default_factory=dict)
    rl_nbdi: dict[str, Any] = field(default_factory=dict)  # (rl_sac: flat methods; rl_spirl / rl_nbdi: by skill mode)
    rl_methods: dict[str, dict[str, Any]] = field(default_factory=dict)  # per method name, e.g. {sac-novelty: {...}}
    methods: list[str] = field(default_factory=lambda: ["nbdi", "spirl", "sac"])
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    # what a seed of ``seeds`` reaches: "skills" (default): seed s's agents run on skill models fit
    # with seed s, so that n seeds are n independent skill fits and agents (the novelty module and
    # its labels stay shared: one dataset, one set of decision points); "rl": one skill fit (seed 0)
    # shared by every seed's agents, the agents alone vary
    seed_scope: str = "skills"
    parallel: int = 2
    report: bool = True


def _deep_merge(*dicts: dict) -> dict:
    out: dict = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def env_slug(env: str) -> str:
    """The part of an rl run's folder name that names its environment: nbdi/Maze40-v0 -> maze40_v0."""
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
    if name.startswith("offline_"):
        from ..rl.offline import OfflineFitConfig

        return OfflineFitConfig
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


def label_suffix(spec: Method, cfg: PipelineConfig) -> str:
    """What sets a method's labels apart from NBDI's (chi(s, a), threshold rule, the pipeline's
    percentile): "" for those, else e.g. ``state``, ``cumsum``, ``p95``. Methods with equal labels
    share one label stage and one skill model."""
    parts = [spec.measure] if spec.measure != "state_action" else []
    if spec.segmentation != "threshold":
        parts.append(spec.segmentation)
    if spec.percentile is not None and spec.percentile != cfg.label_percentile:
        parts.append(f"p{spec.percentile:g}")
    return "_".join(parts)


SEED_SCOPES = ("skills", "rl")


def skills_name(spec: Method, cfg: PipelineConfig, seed: Optional[int] = None) -> str:
    """The skill stage (and folder) a skill method's seed ``seed`` runs on: skills_nbdi[_LABELS],
    skills_spirl[_hK], then ``_sSEED`` where the seed reaches the skill fit (``seed_scope: skills``)."""
    if spec.skill_mode == "nbdi":
        suffix = label_suffix(spec, cfg)
        name = "skills_nbdi" + (f"_{suffix}" if suffix else "")
    else:
        name = "skills_spirl" + (f"_h{spec.skill_length}" if spec.skill_length else "")
    if cfg.seed_scope == "skills":
        if seed is None:
            raise ValueError("skills_name: seed_scope 'skills' fits a skill model per seed; name the seed")
        name += f"_s{seed}"
    return name


def skill_fit_seeds(cfg: PipelineConfig) -> list[Optional[int]]:
    """The seeds of the skill fits: one per pipeline seed (``seed_scope: skills``), else one shared fit."""
    return list(dict.fromkeys(cfg.seeds)) if cfg.seed_scope == "skills" else [None]


def _label_stage(out: Path, data: Path, spec: Method, cfg: PipelineConfig) -> Stage:
    suffix = label_suffix(spec, cfg)
    labels = out / "novelty" / (f"labels_{suffix}.h5" if suffix else "labels.h5")
    percentile = spec.percentile if spec.percentile is not None else cfg.label_percentile
    argv = ["novelty", "label", "--model", str(out / "novelty"), "--data", str(data), "--percentile", str(percentile)]
    if spec.measure != "state_action":
        argv += ["--measure", spec.measure]
    if spec.segmentation != "threshold":
        argv += ["--segmentation", spec.segmentation]
    return Stage("label" + (f"_{suffix}" if suffix else ""), argv + ["--out", str(labels), "--json"], None, [labels],
                 ["novelty"], False, True)


# `skills: {view_convs: novelty}`: each skill fit takes the pipeline's novelty module's convolutions,
# frozen (docs/skills.md, "Fast image fits")
NOVELTY_CONVS = "novelty"


def _skills_config(cfg: PipelineConfig, sp: Method) -> dict:
    """The config of method ``sp``'s skill stage: ``skills``, its mode's section, its fixed length."""
    extra = {"max_skill_length": sp.skill_length} if sp.skill_length else {}
    return _deep_merge(cfg.skills, getattr(cfg, f"skills_{sp.skill_mode}"), extra)


def _skills_stage(out: Path, data: Path, data_dep: list[str], sp: Method, cfg: PipelineConfig,
                  seed: Optional[int]) -> Stage:
    """Method ``sp``'s skill fit for pipeline seed ``seed`` (None: the fit every seed shares)."""
    name = skills_name(sp, cfg, seed)
    argv = ["skills", "fit", "--data", str(data), "--mode", sp.skill_mode, "--out", str(out / name)]
    deps = list(data_dep)
    if sp.uses_labels:
        label = _label_stage(out, data, sp, cfg)
        argv += ["--labels", str(label.outputs[0])]
        deps = [label.name]
    stage_cfg = _skills_config(cfg, sp)
    if seed is not None:
        stage_cfg["seed"] = seed
    if stage_cfg.get("view_convs") == NOVELTY_CONVS:  # the convolutions of this pipeline's ICM
        stage_cfg["view_convs"] = str(out / "novelty")
        deps = [*deps, "novelty"]
    return Stage(name, argv, stage_cfg, [out / name / "checkpoints" / "best.pt"], deps, True, True)


def check_data(path: str) -> None:
    """The dataset a pipeline is given, validated before any stage starts (shapes, dtypes, values,
    episodes: :func:`nbdi.data.validate`): a malformed file is one error naming it, not a failed
    stage's log."""
    ds = load_dataset(path)
    try:
        validate(ds)
    finally:
        ds.close()


def plan(cfg: PipelineConfig) -> list[Stage]:
    out = Path(cfg.out)
    stages: list[Stage] = []
    for key in ("methods", "seeds", "envs"):
        if not getattr(cfg, key):
            raise ValueError(f"pipeline: '{key}' is empty; list at least one")
    require_choice(cfg.seed_scope, "pipeline: seed_scope", SEED_SCOPES)
    bad = [m for m in cfg.methods if m not in METHODS]
    if bad:
        raise ValueError(f"pipeline: unknown method(s) {bad}; known: {', '.join(METHODS)}")
    # rl_methods may name a method this run leaves out (a grid's config keeps its sections while
    # `--set methods=[...]` runs part of it); a name the registry does not know is a typo
    unknown = sorted(set(cfg.rl_methods) - set(METHODS))
    if unknown:
        raise ValueError(f"pipeline: rl_methods names unknown method(s) {unknown}; known: {', '.join(METHODS)}")
    specs = [get_method(m) for m in dict.fromkeys(cfg.methods)]
    convs_from_novelty = any(_skills_config(cfg, sp).get("view_convs") == NOVELTY_CONVS
                             for sp in specs if sp.uses_skills)
    needs_novelty = convs_from_novelty or any(sp.uses_labels or sp.uses_novelty_at_run_time for sp in specs)
    if cfg.data:
        data = Path(cfg.data)
        if not data.exists() and not str(data).startswith("minari:"):
            raise ValueError(f"pipeline: data {data} not found")
        check_data(cfg.data)
        data_dep: list[str] = []
    else:
        data = out / "data.h5"
        if cfg.collector not in COLLECTORS:
            raise ValueError(f"pipeline: unknown collector '{cfg.collector}'; known: {', '.join(COLLECTORS)}")
        data_dep = []
        # flat SAC learns from the task alone: no demonstrations to collect
        if any(sp.uses_skills or sp.offline for sp in specs) or needs_novelty:
            stages.append(Stage("collect", ["collect", cfg.collector, "--out", str(data), "--json"], cfg.collect,
                                [data], [], False, False))
            data_dep = ["collect"]
    names = {st.name for st in stages}

    def add(st: Stage) -> None:  # methods that share a stage run it once
        if st.name not in names:
            names.add(st.name)
            stages.append(st)

    if needs_novelty:
        add(Stage("novelty", ["novelty", "fit", "--data", str(data), "--out", str(out / "novelty")],
                  cfg.novelty, [out / "novelty" / "checkpoints" / "best.pt"], data_dep, True, True))
    # run-time novelty (sac-novelty, nbdi-notermdistr) takes its threshold from NBDI's labels
    nbdi_labels = _label_stage(out, data, get_method("nbdi"), cfg)
    for sp in specs:
        if sp.uses_labels:
            add(_label_stage(out, data, sp, cfg))
        if sp.uses_novelty_at_run_time:
            add(nbdi_labels)
    for seed in skill_fit_seeds(cfg):
        for sp in specs:
            if sp.uses_skills:
                add(_skills_stage(out, data, data_dep, sp, cfg, seed))
    for sp in specs:
        if sp.offline:
            run = out / f"offline_{sp.offline}"
            add(Stage(f"offline_{sp.offline}", ["offline", "fit", "--data", str(data), "--algo", sp.offline, "--out",
                                                str(run)], cfg.offline, [run / "checkpoints" / "best.pt"], data_dep,
                      False, True))
    for env in cfg.envs:  # seed-major, so that an interrupted pipeline has every method's first seeds
        for seed in cfg.seeds:
            for sp in specs:
                m = sp.name
                run = out / "rl" / f"{m}_{env_slug(env)}_s{seed}"
                argv = ["rl", "--env", env, "--method", m, "--seed", str(seed), "--out", str(run)]
                deps = []
                if sp.uses_skills:
                    skills = skills_name(sp, cfg, seed)
                    argv += ["--skills", str(out / skills)]
                    deps = [skills]
                if sp.uses_novelty_at_run_time:
                    argv += ["--novelty", str(out / "novelty"), "--labels", str(nbdi_labels.outputs[0])]
                    deps += [nbdi_labels.name]
                if sp.offline:
                    argv += ["--offline", str(out / f"offline_{sp.offline}")]
                    deps += [f"offline_{sp.offline}"]
                base = getattr(cfg, f"rl_{sp.skill_mode}") if sp.uses_skills else cfg.rl_sac
                stages.append(Stage(f"rl_{m}_{env_slug(env)}_s{seed}", argv,
                                    _deep_merge(cfg.rl, base, cfg.rl_methods.get(m, {})),
                                    [run / "checkpoints" / "policy.pt"], deps, True, True))
    check_stage_configs(cfg, stages)
    return stages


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
    log = stage_log(out, st)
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
        raise StageFailed(f"stage {st.name} failed (exit {proc.returncode}); see {log}:\n{tail}")
    rec = stage_record(st, argv, stdout, time.time() - t0)
    write_json_atomic(_record_path(out, st), rec)
    return rec


def _schedule(out: Path, parallel: int, pending: list, running: dict, done: set, ran: dict, pool,
              procs: _StageProcesses, echo: Callable[[str], None]) -> None:
    """Start every stage whose inputs are ready, up to ``parallel`` at a time, until all ran."""
    while pending or running:
        ready = [st for st in pending if all(d in done for d in st.deps)]
        while ready and len(running) < max(1, parallel):
            st = ready.pop(0)
            pending.remove(st)
            # with stages side by side, each torch stage gets one thread
            argv = _command(out, st, 1 if parallel > 1 else None)
            echo(f"start  {st.name}: nbdi {' '.join(argv)}")
            running[pool.submit(_run_stage, out, st, argv, procs)] = st
        if not running:
            missing = sorted({d for st in pending for d in st.deps} - done)
            raise RuntimeError(f"pipeline: stages wait on {missing}, which cannot run")
        finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
        for fut in finished:
            st = running.pop(fut)
            try:
                rec = fut.result()  # a failed stage stops the pipeline with its log's tail
            except Exception:
                # the pool still waits for the stages running beside it (minutes to hours): say so
                others = sorted(s.name for s in running.values())
                if others:
                    echo(f"failed {st.name}; waiting for {', '.join(others)} to finish (an interrupt stops "
                         "them; a rerun resumes them)")
                raise
            done.add(st.name)
            ran[st.name] = rec["seconds"]
            echo(f"done   {st.name} ({rec['seconds']:.0f} s)")


def run_pipeline(cfg: PipelineConfig, *, dry_run: bool = False, echo: Callable[[str], None] = print,
                 backend: str = "local", ray_options: Any = None, only: list[str] = (),
                 skip: list[str] = ()) -> dict:
    """Plan the stages of ``cfg``, run those not reused (``backend``: ``local`` subprocesses, or
    ``ray`` tasks with ``ray_options``, a :class:`nbdi.experiments.ray_backend.RayOptions`) and
    write the report over the rl runs. ``only`` / ``skip``: stage names or patterns, to run part
    of the plan (:func:`nbdi.experiments.stages.select_stages`)."""
    out = Path(cfg.out)
    stages = plan(cfg)
    left_out: dict[str, str] = {}
    if only or skip:
        stages, left_out = select_stages(stages, reused_stages(out, stages), only, skip)
        for name, why in left_out.items():
            echo(f"leave  {name}: {why}")
    if dry_run:
        res = execute(stages, out, parallel=cfg.parallel, dry_run=True, echo=echo, backend=backend)
        return {**res, **({"left_out": sorted(left_out)} if left_out else {})}
    # one pipeline per folder: a second one would start the same stages again beside the first
    # (each `--overwrite`s what the other is writing) and finish with a record of neither
    lock = FolderLock(out, PIPELINE_LOCK, "pipeline's folder")
    try:
        write_text_atomic(out / "pipeline.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
        summary = execute(stages, out, parallel=cfg.parallel, echo=echo, backend=backend, ray_options=ray_options)
        if left_out:
            summary["left_out"] = sorted(left_out)
        if cfg.report:
            from .report import write_report

            rl_runs = sorted(p.parent.parent for p in (out / "rl").glob("*/checkpoints/policy.pt"))
            if rl_runs:
                summary["report"] = write_report(rl_runs, out / "report")
        write_json_atomic(out / "pipeline_summary.json", summary)
    finally:
        lock.release()
    return summary


BACKENDS = ("local", "ray")


def execute(stages: list[Stage], out: Path, *, parallel: int = 2, dry_run: bool = False,
            echo: Callable[[str], None] = print, backend: str = "local", ray_options: Any = None) -> dict:
    """Run the stages that are not reused, inputs first. ``local``: up to ``parallel`` subprocesses
    at a time, the first failure stops the run. ``ray``: every stage a Ray task as soon as its
    inputs exist; a failed stage is retried, then reported, while independent stages go on."""
    if backend not in BACKENDS:
        raise ValueError(f"pipeline: unknown backend '{backend}'; known: {', '.join(BACKENDS)}")
    done = reused_stages(out, stages)
    for name in sorted(done):
        echo(f"reuse  {name}")
    pending = [st for st in stages if st.name not in done]
    if dry_run:
        for st in pending:
            echo(f"would run  {st.name}: nbdi {' '.join(st.argv)}")
        return {"reused": sorted(done), "to_run": [st.name for st in pending]}
    t0 = time.time()
    reused = sorted(done)
    if backend == "ray":
        from .ray_backend import RayOptions, run_on_ray

        result = run_on_ray(out, stages, pending, done, ray_options or RayOptions(), echo)
        return {"out": str(out), "ran": result["ran"], "reused": reused, "seconds": round(time.time() - t0, 1),
                "stages": result["table"], **({"failed": result["failed"]} if result["failed"] else {})}
    ran: dict[str, float] = {}
    running: dict = {}
    procs = _StageProcesses()
    from .. import interrupts

    try:
        with ThreadPoolExecutor(max_workers=max(1, parallel)) as pool:
            try:
                _schedule(out, parallel, pending, running, done, ran, pool, procs, echo)
            except KeyboardInterrupt:
                procs.stop_all(interrupts.received() or signal.SIGINT)
                raise
    except KeyboardInterrupt:
        # an interrupt while the pool waits for the stages still running (after one failed): they
        # get it too, rather than outliving the pipeline
        procs.stop_all(interrupts.received() or signal.SIGINT)
        raise
    return {"out": str(out), "ran": ran, "reused": reused, "seconds": round(time.time() - t0, 1)}


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pipeline", help="run collect -> novelty -> label -> skills -> rl for methods x seeds",
                       description="Run the whole NBDI pipeline from one YAML config (see "
                                   "configs/maze_results.yaml): collect demonstrations, fit the novelty "
                                   "module, label decision points, fit NBDI and SPiRL skill models, and train "
                                   "every method x seed x environment with `nbdi rl`, then `nbdi report`. "
                                   "Stages whose outputs exist and whose command is unchanged are reused; "
                                   "interrupted ones continue; independent stages run in parallel.")
    add_plan_arguments(p, "pipeline YAML")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set parallel=1 (repeatable)")
    p.add_argument("--only", action="append", default=[], metavar="STAGE",
                   help="run only this stage (a name from --dry-run, or a pattern such as 'rl_*'), with the "
                        "upstream stages it reads that are not done yet (repeatable)")
    p.add_argument("--skip", action="append", default=[], metavar="STAGE",
                   help="leave this stage (name or pattern) out, and every stage that reads it while it is not "
                        "done (repeatable)")
    add_backend_arguments(p)
    p.set_defaults(func=cmd_pipeline)


def add_plan_arguments(p: argparse.ArgumentParser, config_help: str) -> None:
    """``CONFIG``, ``--out`` and ``--dry-run``: what `nbdi pipeline` and `nbdi sweep` share."""
    p.add_argument("config", metavar="CONFIG", help=config_help)
    p.add_argument("--out", metavar="DIR", help="output folder (overrides the config's out)")
    p.add_argument("--dry-run", action="store_true", help="list the stages that would run, run nothing")


def add_backend_arguments(p: argparse.ArgumentParser) -> None:
    """``--backend local|ray`` and the Ray backend's options (docs/scale-out.md)."""
    g = p.add_argument_group("backend", "where the stages run (docs/scale-out.md)")
    g.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local (default): subprocesses here, `parallel` at a time; ray: one Ray task per "
                        "stage, started as soon as its inputs exist (needs `pip install nbdi[ray]`)")
    g.add_argument("--address", metavar="ADDR", help="Ray: the cluster to join (e.g. auto, or HOST:6379 from "
                   "`ray start --head`); default: start a local Ray instance on this machine's CPUs")
    g.add_argument("--cpus-per-stage", type=float, default=1.0, metavar="N",
                   help="Ray: CPUs each stage asks for (its torch threads; default 1)")
    g.add_argument("--sync", action="store_true", help="Ray: for a cluster without shared storage, ship each "
                   "stage's inputs to its node and copy its run folder back to this machine when it ends")


def backend_options(args: argparse.Namespace) -> Any:
    """The :class:`~nbdi.experiments.ray_backend.RayOptions` of ``--backend ray`` (None for local);
    the Ray flags with the local backend are an error rather than silently ignored."""
    if args.backend != "ray":
        given = [flag for flag, on in (("--address", args.address is not None), ("--sync", args.sync),
                                       ("--cpus-per-stage", args.cpus_per_stage != 1.0)) if on]
        if given:
            raise ValueError(f"{', '.join(given)}: options of --backend ray (this run uses the local backend)")
        return None
    from .ray_backend import RayOptions

    return RayOptions(address=args.address, cpus_per_stage=args.cpus_per_stage, sync=args.sync)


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
    summary = run_pipeline(cfg, dry_run=args.dry_run, echo=lambda m: print(m, file=sys.stderr),
                           backend=args.backend, ray_options=backend_options(args), only=args.only, skip=args.skip)
    print(json_line(summary))
    return 1 if summary.get("failed") else 0
