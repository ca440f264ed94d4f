"""Importing gymnasium-robotics quietly: its import prints registration warnings, log lines and a
notice on stderr (about Adroit reward versions) that have nothing to do with the environments used
here."""

from __future__ import annotations

import contextlib
import importlib
import io
import logging
import sys
import warnings
from types import ModuleType

# the one notice dropped; anything else the import prints still reaches stderr
_ADROIT_NOTICE = "environment's reward functions were updated"


def import_robotics(module: str) -> ModuleType:
    """``importlib.import_module(module)`` with gymnasium-robotics' import-time noise silenced."""
    printed = io.StringIO()
    try:
        with warnings.catch_warnings(), contextlib.redirect_stderr(printed):
            warnings.simplefilter("ignore")
            logging.getLogger("gymnasium_robotics").setLevel(logging.ERROR)
            return importlib.import_module(module)
    finally:
        rest = [line for line in printed.getvalue().splitlines() if _ADROIT_NOTICE not in line]
        if rest:
            print("\n".join(rest), file=sys.stderr)
