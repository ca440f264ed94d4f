"""A pipeline's stages and their records, shared by the backends that run them
(:mod:`nbdi.experiments.pipeline` locally, :mod:`nbdi.experiments.ray_backend` on Ray) and by
sweeps (:mod:`nbdi.experiments.sweep`).

A stage is one ``nbdi`` command. Its config goes to ``HOME/configs/STAGE.yaml``, its log to
``HOME/logs/STAGE.log`` and, once it finishes, its record (the command, the config and the JSON
summary it printed) to ``HOME/stages/STAGE.json``; ``HOME`` is the pipeline's folder. A stage is
reused when its record matches its command and config and its outputs exist.
"""

from __future__ import annotations

import fnmatch
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import yaml

from ..io import write_text_atomic


@dataclass
class Stage:
    name: str
    argv: list[str]
    config: Optional[dict]  # written to OUT/configs/NAME.yaml and passed as --config
    outputs: list[Path]
    deps: list[str]
    resumable: bool
    torch: bool  # uses torch (one thread when run beside others)
    # the pipeline folder that holds its record, log and config (None: the pipeline's out; a sweep
    # runs the stages of several pipelines together)
    home: Optional[Path] = None

    @property
    def short(self) -> str:
        """The name within its pipeline (a sweep names stages ``MEMBER/STAGE``): its record's,
        log's and config's file name."""
        return self.name.rsplit("/", 1)[-1]


def _record_path(out: Path, st: Stage) -> Path:
    return (st.home or out) / "stages" / f"{st.short}.json"


class StageFailed(RuntimeError):
    """A stage's command exited non-zero (the message names the stage, its exit code and its
    log's tail): a failed experiment, reported as such, not a programming error."""


# commands that start again with --overwrite, having no --resume (their run folder may hold an
# interrupted run's files)
OVERWRITE_COMMANDS = (("collect",), ("offline", "fit"))


def _result_section(config: Optional[dict]) -> dict:
    """A stage's config section less what does not change its result: ``threads`` (how fast it
    runs). A finished stage whose section differs in threads alone is reused, an interrupted one
    continues; redoing it would overwrite a finished run (hours of a flat maze agent) for nothing."""
    return {k: v for k, v in (config or {}).items() if k != "threads"}


def is_done(out: Path, st: Stage) -> bool:
    rec = _record_path(out, st)
    if not rec.exists():
        return False
    try:
        r = json.loads(rec.read_text())
    except json.JSONDecodeError:
        return False
    return (r.get("argv") == st.argv and _result_section(r.get("config")) == _result_section(st.config)
            and all(p.exists() for p in st.outputs))


def _command(out: Path, st: Stage, threads: Optional[int] = None) -> list[str]:
    """The stage's command line: nbdi's own ``--threads`` where ``threads`` is given (torch stages;
    a ``threads`` value in the stage's section still takes precedence), its argv, ``--config`` with
    its config section, and ``--resume`` or ``--overwrite`` as its state asks."""
    config = dict(st.config or {})
    argv = (["--threads", str(int(threads))] if threads and st.torch else []) + list(st.argv)
    path = (st.home or out) / "configs" / f"{st.short}.yaml"
    # the section the stage last started with: an interrupted stage whose section changed since
    # cannot continue its checkpoint (another model, another budget) and is redone from scratch
    # (its threads aside: sections written before --threads carried the pipeline's there)
    previous = (yaml.safe_load(path.read_text()) or {}) if path.exists() else None
    changed = previous is not None and _result_section(previous) != _result_section(config)
    if config:
        write_text_atomic(path, yaml.safe_dump(config, sort_keys=False))
        argv += ["--config", str(path)]
    elif previous is not None:
        path.unlink()
    started = any(p.exists() for p in st.outputs) or any(
        (Path(a) / "config.yaml").exists() for a in out_args(st.argv))
    # a stage that runs although it finished before (its command, config or an input changed)
    # is redone from scratch; one that never finished continues, unless its section changed
    finished_before = _record_path(out, st).exists()
    if st.resumable and started and not finished_before and not changed:
        argv.append("--resume")
    elif st.resumable or any(tuple(st.argv[:len(c)]) == c for c in OVERWRITE_COMMANDS):
        argv.append("--overwrite")
    return argv


def out_args(argv: list[str]) -> list[str]:
    """The values of ``--out`` in a command line: what the stage writes."""
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--out"]


def stage_log(out: Path, st: Stage) -> Path:
    return (st.home or out) / "logs" / f"{st.short}.log"


def stage_record(st: Stage, argv: list[str], summary_stdout: str, seconds: float, **extra: Any) -> dict:
    """The record of a finished stage (``OUT/stages/STAGE.json``): what reuse compares, the exact
    command and the JSON summary line it printed."""
    summary: Any = None
    for line in reversed(summary_stdout.strip().splitlines()):
        try:
            summary = json.loads(line)
            break
        except json.JSONDecodeError:
            continue
    return {"argv": st.argv, "config": st.config, "command": "nbdi " + " ".join(argv), "summary": summary,
            "seconds": round(seconds, 1), **extra}


def reused_stages(out: Path, stages: list[Stage]) -> set[str]:
    """The stages that need not run: finished with the same command and config, outputs present,
    every input stage reused too (a stage downstream of one that runs again runs again); the list
    is in plan order, inputs first."""
    done: set[str] = set()
    for st in stages:
        if is_done(out, st) and all(d in done for d in st.deps):
            done.add(st.name)
    return done


def select_stages(stages: list[Stage], done: set[str], only: list[str] = (), skip: list[str] = ()
                  ) -> tuple[list[Stage], dict[str, str]]:
    """Part of a plan: ``only`` (stage names or shell-style patterns such as ``rl_*``) keeps the
    matching stages and the upstream stages they read that are not reused; ``skip`` leaves the
    matching stages out, and with them every stage that reads one of them not reused (it could not
    run). Reused stages stay in the list (they run nothing and their outputs feed the rest).
    Returns the stages kept, plan order, and ``{name: why}`` for those left out. A pattern that
    matches no stage is an error naming the plan's stages."""
    names = [st.name for st in stages]
    by_name = {st.name: st for st in stages}

    def matching(patterns: list[str], flag: str) -> set[str]:
        found: set[str] = set()
        for pat in patterns:
            hit = {n for n in names if fnmatch.fnmatchcase(n, pat)}
            if not hit:
                raise ValueError(f"{flag} {pat}: no stage of this plan matches; its stages: {', '.join(names)}")
            found |= hit
        return found

    left_out: dict[str, str] = {}
    keep = set(names)
    if only:
        wanted = matching(list(only), "--only")
        need, todo = set(), list(wanted)
        while todo:  # the chosen stages and the upstream ones they read that must run first
            n = todo.pop()
            if n in need:
                continue
            need.add(n)
            todo += [d for d in by_name[n].deps if d not in done]
        keep = need | done
        left_out.update({n: "not asked for (--only)" for n in names if n not in keep})
    if skip:
        skipped = matching(list(skip), "--skip") - done
        for st in stages:  # plan order: inputs first, so a skip reaches everything downstream of it
            if st.name not in keep:
                continue
            if st.name in skipped:
                keep.discard(st.name)
                left_out[st.name] = "skipped (--skip)"
            elif any(d not in keep and d not in done for d in st.deps):
                keep.discard(st.name)
                left_out[st.name] = "reads a stage left out"
    return [st for st in stages if st.name in keep], left_out
