"""Argument helpers shared by the command groups: a group, ``--config`` / ``--set``,
``--resume`` / ``--overwrite``, and the typed config a command's arguments resolve to."""

from __future__ import annotations

import argparse
from typing import Any


def add_group(sub: argparse._SubParsersAction, name: str, help: str, description: str,
              metavar: str = "SUBCOMMAND") -> argparse._SubParsersAction:
    """A command group (``nbdi NAME ...``); without a subcommand it prints its own help."""
    group = sub.add_parser(name, help=help, description=description)
    group.set_defaults(group_parser=group)
    return group.add_subparsers(dest=f"{name}_command", metavar=metavar)


def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeatable ``--set key=value``, for commands with a typed config."""
    p.add_argument("--config", metavar="YAML", help="load config values from a YAML file "
                   "(e.g. a previous run's config.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set batch_size=64 (repeatable)")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue an existing run folder (without --config, "
                   "from the config.yaml it recorded: only the values to change need flags)")
    g.add_argument("--overwrite", action="store_true", help="replace the results in an existing run folder")


def config_from_args(cls: type, args: argparse.Namespace, flags: dict[str, str], extra: tuple[str, ...] = ()) -> Any:
    """The typed config of a command: defaults, then ``--config FILE``, then ``--set k=v``, then
    ``extra`` and the command's own flags (``{attribute of args: config key}``) that were given.
    ``--resume`` without ``--config`` starts from the run folder's own ``config.yaml`` (the config
    it ran with), so that ``--resume --steps N`` continues a run as it was."""
    from pathlib import Path

    from .config import load_config

    config = getattr(args, "config", None)
    out = getattr(args, "out", None)
    if config is None and getattr(args, "resume", False) and out and (Path(out) / "config.yaml").is_file():
        config = Path(out) / "config.yaml"

    overrides = list(getattr(args, "overrides", [])) + list(extra)
    for flag, key in flags.items():
        value = getattr(args, flag, None)
        if value is not None:
            overrides.append(f"{key}={value}")
    return load_config(cls, config, overrides)
