"""The ``nbdi`` command line. Subcommands are grouped by pipeline stage; each stage module
contributes its own group through ``add_commands(subparsers)`` (listed in ``COMMAND_MODULES``),
so a new stage is a new module plus one line here. Heavy imports (torch, MuJoCo) happen inside
the handlers so that ``nbdi --help`` stays fast."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .memory import reuse_large_allocations
from .progress import close_all

COMMAND_MODULES = [
    "nbdi.data.cli",  # nbdi data inspect | convert | sample | synthetic
    "nbdi.collect.cli",  # nbdi collect maze | kitchen
    "nbdi.novelty.cli",  # nbdi novelty fit | score | label | show
    "nbdi.skills.cli",  # nbdi skills fit
    "nbdi.rl.cli",  # nbdi rl
    "nbdi.experiments.pipeline",  # nbdi pipeline
    "nbdi.experiments.sweep",  # nbdi sweep
    "nbdi.experiments.report",  # nbdi report
    "nbdi.experiments.studies",  # nbdi study
    "nbdi.analysis.agent_pictures",  # nbdi behaviour
    "nbdi.analysis.kitchen_pictures",  # nbdi kitchen filmstrip | timeline
    "nbdi.analysis.maze_pictures",  # nbdi maze render | info
    "nbdi.analysis.stacking_pictures",  # nbdi stacking filmstrip | views
    "nbdi.experiments.grid_study",  # nbdi grid-study
    "nbdi.demo",  # nbdi demo
]

EPILOG = """pipeline: data -> novelty -> decision points -> skills -> rl -> report.
Run `nbdi COMMAND --help` for the options of each command. Every command that produces results
writes a run folder (config.yaml, metrics.csv, log.txt, checkpoints/, plots/)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nbdi",
        description="NBDI: skill-based RL from task-agnostic demonstrations, with skills that end "
                    "at novelty-based decision points (Kim et al., ICML 2025).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    from . import __version__

    parser.add_argument("--version", action="version", version=f"nbdi {__version__}")
    parser.add_argument("--threads", type=_positive_int, metavar="N",
                        help="torch threads for this command (default: torch's own, one per core). "
                             "Use 1 when two nbdi commands share the machine: at small batches two "
                             "commands each on all cores slow each other down many times over. A "
                             "config's own 'threads' value (rl, skills, novelty) takes precedence.")
    parser.add_argument("--trust-checkpoint", action="store_true",
                        help="load checkpoints (.pt) in full, pickled objects included. By default they load as "
                             "data only (tensors, numbers, strings, lists, dicts), and one that holds more is "
                             "refused: unpickling a file from elsewhere can run any code it carries. Applies to "
                             "this command and the stages a pipeline starts (NBDI_TRUST_CHECKPOINTS=1).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        importlib.import_module(module).add_commands(sub)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    from .config import ConfigError
    from .data.errors import DatasetError
    from .experiments.stages import StageFailed
    from .runs import RunFolderError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        # a group without a subcommand prints that group's help
        (getattr(args, "group_parser", None) or parser).print_help()
        return 0 if args.command is None else 2
    if args.trust_checkpoint:
        from .checkpoints import TRUST_ENV  # here, not at the top: it imports torch

        os.environ[TRUST_ENV] = "1"  # inherited by the stages a pipeline starts
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    reuse_large_allocations()  # training steps reuse their large tensors' pages (nbdi/memory.py)
    from . import interrupts

    interrupts.install()
    try:
        rc = int(args.func(args) or 0)
        interrupts.raise_if_interrupted()  # an interrupt that a library swallowed
        return rc
    except (DatasetError, ConfigError, RunFolderError, ValueError) as exc:
        # bad input (data, config, layout, arguments): one line naming the problem; a
        # programming error raises something else and keeps its traceback. NBDI_DEBUG=1 shows all.
        if os.environ.get("NBDI_DEBUG"):
            raise
        close_all()  # the line of its own, not the end of a progress bar's
        print(f"nbdi: error: {exc}", file=sys.stderr)
        return 2
    except StageFailed as exc:
        # a pipeline stage failed: its name, exit code and log's tail, without the driver's traceback
        if os.environ.get("NBDI_DEBUG"):
            raise
        close_all()
        print(f"nbdi: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        # the file system refused (a folder where a file goes, no permission, no space): the path
        # the user gave (a rename's target, not its temporary source) and the reason
        if os.environ.get("NBDI_DEBUG"):
            raise
        where = exc.filename2 if exc.filename2 is not None else exc.filename
        close_all()
        print(f"nbdi: error: {where}: {exc.strerror or exc}" if where else f"nbdi: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("nbdi: interrupted; nothing partial was written (rerun with --resume where the command takes it)",
              file=sys.stderr)
        return interrupts.EXIT_CODES.get(interrupts.received(), 130)


def run() -> None:
    """The ``nbdi`` command: :func:`main`, then exit; an interrupted command exits at once."""
    from . import interrupts

    rc = main()
    if interrupts.received() is not None:
        interrupts.exit_after_interrupt(rc)
    sys.exit(rc)


if __name__ == "__main__":  # pragma: no cover
    run()
