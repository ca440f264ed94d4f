"""``nbdi study``: the project's studies, one module each (``nbdi study --list``). Each module
defines a :class:`nbdi.experiments.study.Study` named ``STUDY``, and its line in ``STUDY_MODULES``
registers it: a new study is a new module plus one line here."""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
from pathlib import Path

from ...io import json_line
from ..study import Study, StudyContext, StudyFailed, run_study

STUDY_MODULES = [
    "nbdi.experiments.studies.figures",  # the maze renders
    "nbdi.experiments.studies.grid",  # the grid study (Figure 3)
    "nbdi.experiments.studies.novelty_figures",  # the ICM's pictures on SPiRL's sample and maze data
    "nbdi.experiments.studies.maze",  # NBDI vs SPiRL vs SAC on the 40x40 and 30x30 mazes
    "nbdi.experiments.studies.stacking",  # the block-stacking experiment
    "nbdi.experiments.studies.baselines.study",  # every baseline and ablation, maze and kitchen
    "nbdi.experiments.studies.kitchen.study",  # the kitchen experiment, its calibration and min-length studies
    "nbdi.experiments.studies.termination",  # which termination head learns the labels, against their ceiling
    "nbdi.experiments.studies.compare",  # NBDI against the controls that isolate where skills end, 5 seeds
]



@functools.lru_cache(maxsize=1)
def all_studies() -> dict[str, Study]:
    """Every registered study by name. Imported on first use, not with the command line (the
    studies import the library's stages, and `nbdi --help` stays fast)."""
    found = {}
    for module in STUDY_MODULES:
        study = importlib.import_module(module).STUDY
        found[study.name] = study
    return found


def get_study(name: str) -> Study:
    studies = all_studies()
    if name not in studies:
        raise ValueError(f"unknown study '{name}'; known: {', '.join(studies)}")
    return studies[name]


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="run one of the project's studies: it regenerates its results page",
                       description="Run a study: the commands, pipelines and analyses behind one results page "
                                   "(or set of figures), in named parts; it writes the page, its records and "
                                   "its pictures under --docs. `nbdi study --list` names every study with its "
                                   "budget and parts. Pipelines reuse their finished stages, so a rerun costs "
                                   "only what changed; --resume also skips the parts that finished before.")
    p.add_argument("name", nargs="?", metavar="NAME", help="the study (see --list)")
    p.add_argument("--list", action="store_true", help="name every study, its question, budget and parts")
    p.add_argument("--only", action="append", default=[], metavar="PART", help="run this part only (repeatable)")
    p.add_argument("--skip", action="append", default=[], metavar="PART", help="leave this part out (repeatable)")
    p.add_argument("--resume", action="store_true",
                   help="skip the parts that finished in an earlier run (their records in RUNS/studies/NAME/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of every pipeline the chosen parts run, e.g. --set 'methods=[nbdi,spirl]' "
                        "to run part of a baselines grid (repeatable)")
    p.add_argument("--dry-run", action="store_true", help="list the parts that would run, run nothing")
    p.add_argument("--runs", default="runs", metavar="DIR", help="where run folders go (default runs/)")
    p.add_argument("--docs", default="docs", metavar="DIR", help="where pages and pictures go (default docs/)")
    p.set_defaults(func=cmd_study)


def cmd_study(args: argparse.Namespace) -> int:
    if args.list or not args.name:
        for s in all_studies().values():
            print(f"{s.name:18s} {s.question} [{s.budget}]")
            for part in s.parts:
                print(f"  {part.name:16s} {part.makes}")
        return 0 if args.list else 2
    study = get_study(args.name)
    ctx = StudyContext(runs=Path(args.runs), docs=Path(args.docs), overrides=list(args.overrides))
    try:
        summary = run_study(study, ctx, only=args.only, skip=args.skip, resume=args.resume, dry_run=args.dry_run)
    except StudyFailed as exc:
        print(f"nbdi: error: study {study.name}: {exc}", file=sys.stderr)
        return 1
    print(json_line(summary))
    return 0
