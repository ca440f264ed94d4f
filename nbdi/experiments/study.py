"""``nbdi study NAME``: a study is the code that makes one results page (or a set of figures), in
named parts that each run commands, pipelines or Python and write pages, records and pictures
under ``docs/``. The studies themselves are modules of :mod:`nbdi.experiments.studies`, one per
study, each registered there; this module holds what they share:

- :class:`Study` and :class:`Part`: a name, what it makes, its budget on this project's 2-core
  machines, and its parts in order;
- :class:`StudyContext`: where run folders go (``--runs``, default ``runs/``) and pages go
  (``--docs``, default ``docs/``), and the calls a part makes: ``nbdi(...)`` (a command in a
  subprocess of its own, its JSON summary returned), ``pipeline(...)`` (a pipeline config),
  ``publish(...)`` (a file copied into the docs, atomically);
- :func:`run_study`: the parts chosen (``--only`` / ``--skip``) in order; each finished part leaves
  a record ``RUNS/studies/NAME/PART.json``, so that ``--resume`` goes on after the last one that
  finished. Pipelines reuse their finished stages either way: rerunning a study costs only what
  changed.

A failed part stops the study (:class:`StudyFailed`, exit 1); what the parts before it wrote stays.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from ..config import load_config
from ..io import atomic_path, write_json_atomic
from . import pipeline as pipelines

REPO = Path(__file__).resolve().parents[2]  # the checkout: the studies' pipeline configs are in configs/


class StudyFailed(RuntimeError):
    """A part's command, pipeline stage or check failed (the message names the part)."""


@dataclass
class StudyContext:
    runs: Path  # run folders (pipelines, probes, pictures before they are published)
    docs: Path  # pages, records and pictures
    configs: Path = REPO / "configs"
    echo: Callable[[str], None] = field(default=lambda m: print(m, file=sys.stderr))
    part: str = ""  # the part running (named in failures)
    overrides: list[str] = field(default_factory=list)  # `nbdi study --set`: for every pipeline the parts run

    def nbdi(self, *argv: Any, threads: Optional[int] = 1, log: Optional[Path] = None) -> Any:
        """``nbdi [--threads N] ARGV`` in a subprocess; its progress goes to stderr (or to ``log``), its
        summary (the last JSON line it prints, if any) is returned. A non-zero exit is
        :class:`StudyFailed`."""
        cmd = [sys.executable, "-m", "nbdi", *(["--threads", str(threads)] if threads else []), *map(str, argv)]
        self.echo(f"  nbdi {' '.join(cmd[3:])}")
        if log is not None:
            Path(log).parent.mkdir(parents=True, exist_ok=True)
            with open(log, "w") as err:
                done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        else:
            done = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
        if done.returncode != 0:
            where = f" (its log: {log})" if log is not None else ""
            raise StudyFailed(f"part {self.part}: `nbdi {' '.join(cmd[3:])}` exited {done.returncode}{where}")
        for line in reversed(done.stdout.strip().splitlines()):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
        return None

    def nbdi_each(self, commands: list[tuple[list[Any], Path]], parallel: int = 2) -> list[Any]:
        """Several ``nbdi`` commands ``(argv, log)``, ``parallel`` at a time, one torch thread each
        (two commands that each use every core slow each other down many times over)."""
        with ThreadPoolExecutor(max_workers=max(1, parallel)) as pool:
            return list(pool.map(lambda c: self.nbdi(*c[0], threads=1, log=c[1]), commands))

    def pipeline(self, config: str, *overrides: str, only: tuple[str, ...] = ()) -> dict:
        """Run the pipeline config ``configs/CONFIG`` (``--set`` style ``overrides``, then the study's
        own; ``out`` is placed under ``--runs``); its finished stages are reused. Returns its summary."""
        overrides = [*overrides, *self.overrides]
        cfg = load_config(pipelines.PipelineConfig, self.configs / config, overrides)
        if Path(cfg.out).parts[:1] == ("runs",):  # the configs' runs/NAME, under --runs
            cfg.out = str(self.runs / Path(cfg.out).relative_to("runs"))
        self.echo(f"  nbdi pipeline {self.configs / config}{''.join(f' --set {o}' for o in overrides)}")
        summary = pipelines.run_pipeline(cfg, echo=lambda m: self.echo(f"    {m}"), only=list(only))
        if summary.get("failed"):
            raise StudyFailed(f"part {self.part}: pipeline {config}: stages failed: {', '.join(summary['failed'])}")
        return summary

    def run_path(self, *parts: str) -> Path:
        return self.runs.joinpath(*parts)

    def doc_path(self, *parts: str) -> Path:
        return self.docs.joinpath(*parts)

    def publish(self, src: Path, dest: str) -> Path:
        """Copy ``src`` to ``DOCS/dest`` atomically (a reader never sees half a page)."""
        src, target = Path(src), self.docs / dest
        if not src.exists():
            raise StudyFailed(f"part {self.part}: {src} was not made, so {target} cannot be published")
        with atomic_path(target, suffix=src.suffix) as tmp:
            shutil.copyfile(src, tmp)
        return target

    def publish_report(self, report: Path, stem: str, curves_prefix: str = "") -> None:
        """An `nbdi report` folder into the docs: ``STEM_results.md``, ``STEM_skill_lengths.md``,
        ``STEM_results.json``, ``STEM_paired.md`` (those it has) and its curves (``PREFIXcurves_*.png`` beside them);
        ``stem`` is docs-relative, e.g. ``results/maze/maze``."""
        self.publish(report / "results.md", f"{stem}_results.md")
        for name, dest in (("skill_lengths.md", "skill_lengths.md"), ("results.json", "results.json"),
                           ("paired.md", "paired.md")):
            if (report / name).exists():
                self.publish(report / name, f"{stem}_{dest}")
        for curve in sorted(Path(report).glob("curves_*.png")):
            self.publish(curve, str(Path(stem).parent / f"{curves_prefix}{curve.name}"))

    def write_page(self, dest: str, text: str) -> Path:
        """Write a page (or record) ``DOCS/dest`` atomically."""
        target = self.docs / dest
        with atomic_path(target, suffix=target.suffix) as tmp:
            tmp.write_text(text)
        return target


@dataclass(frozen=True)
class Part:
    name: str
    makes: str  # what it writes, in a few words
    run: Callable[[StudyContext], Any]


@dataclass(frozen=True)
class Study:
    name: str
    question: str  # what the study asks, one line
    budget: str  # its wall time on this project's 2-core machines
    parts: tuple[Part, ...]

    def part_names(self) -> list[str]:
        return [p.name for p in self.parts]


def printed(fn: Callable, *args: Any, **kwargs: Any) -> str:
    """What ``fn`` prints: the page modules print their pages line by line, as they compute them."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        fn(*args, **kwargs)
    return out.getvalue()


def _record(ctx: StudyContext, study: Study, part: Part) -> Path:
    return ctx.runs / "studies" / study.name / f"{part.name}.json"


def chosen_parts(study: Study, only: list[str] = (), skip: list[str] = ()) -> list[Part]:
    """The parts ``only`` names (all by default) less those ``skip`` names, in the study's order."""
    names = study.part_names()
    for flag, given in (("--only", only), ("--skip", skip)):
        unknown = [n for n in given if n not in names]
        if unknown:
            raise ValueError(f"study {study.name}: {flag} {', '.join(unknown)}: no such part; its parts: "
                             f"{', '.join(names)}")
    return [p for p in study.parts if (not only or p.name in only) and p.name not in skip]


def run_study(study: Study, ctx: StudyContext, *, only: list[str] = (), skip: list[str] = (),
              resume: bool = False, dry_run: bool = False) -> dict:
    """Run the chosen parts in order (``resume``: not those recorded finished); a record per part."""
    parts = chosen_parts(study, only, skip)
    ran, kept = {}, []
    for part in parts:
        record = _record(ctx, study, part)
        if resume and record.exists():
            ctx.echo(f"done before  {part.name}")
            kept.append(part.name)
            continue
        if dry_run:
            ctx.echo(f"would run  {part.name}: {part.makes}")
            continue
        ctx.echo(f"part {part.name}: {part.makes}")
        ctx.part = part.name
        t0 = time.time()
        result = part.run(ctx)
        seconds = round(time.time() - t0, 1)
        write_json_atomic(record, {"study": study.name, "part": part.name, "seconds": seconds,
                                   "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                   **({"result": result} if isinstance(result, dict) else {})})
        ran[part.name] = seconds
        ctx.echo(f"done   {part.name} ({seconds:.0f} s)")
    if dry_run:
        return {"study": study.name, "to_run": [p.name for p in parts if p.name not in kept], "done_before": kept}
    return {"study": study.name, "ran": ran, "done_before": kept}
