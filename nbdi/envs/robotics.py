"""Importing gymnasium-robotics quietly: its import prints registration warnings and log lines
(e.g. about Adroit reward versions) that have nothing to do with the environments used here."""

from __future__ import annotations

import importlib
import logging
import warnings
from types import ModuleType


def import_robotics(module: str) -> ModuleType:
    """``importlib.import_module(module)`` with gymnasium-robotics' import-time noise silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logging.getLogger("gymnasium_robotics").setLevel(logging.ERROR)
        return importlib.import_module(module)
