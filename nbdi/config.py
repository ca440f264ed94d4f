"""Typed configs: dataclasses whose defaults are the paper's values, loadable from YAML and
overridable from the command line with ``--set section.key=value``.

Every run saves its resolved config (``config.yaml`` in the run folder), so a run can be
repeated from that file alone: ``nbdi <command> --config RUN/config.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Iterable, TypeVar

import yaml

from .io import write_text_atomic

C = TypeVar("C")


class ConfigError(ValueError):
    """A config file or override that does not fit the config's fields, types or ranges (every
    config's range checks raise it, through :func:`require`, :func:`require_choice` and
    :func:`require_ranges`; it is a ``ValueError``, so a command reports it as bad input, exit 2)."""


def require(ok: bool, key: str, expected: str, found: Any) -> None:
    """A config value's range check, for a config's ``__post_init__``: ``ConfigError`` naming the
    key, what was expected and what was found."""
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, found {found!r}")


def require_choice(value: Any, key: str, choices: Iterable[Any]) -> None:
    """A config value that must be one of ``choices``: ``ConfigError`` naming them."""
    choices = list(choices)
    require(value in choices, key, "one of " + ", ".join(map(str, choices)), value)


def positive(value: Any) -> bool:
    """A finite number above 0."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def require_ranges(cfg: Any, *, at_least_one: Iterable[str] = (), at_least_zero: Iterable[str] = (),
                   positive_finite: Iterable[str] = (), fraction: Iterable[str] = ()) -> None:
    """The usual range checks of a config's ``__post_init__``, by field name: whole numbers >= 1
    (sizes, counts) or >= 0, positive finite numbers (rates), fractions in [0, 1). A field whose
    value is None (an unset optional) passes."""
    def whole(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    for key in at_least_one:
        v = getattr(cfg, key)
        require(v is None or (whole(v) and v >= 1), key, "a whole number >= 1", v)
    for key in at_least_zero:
        v = getattr(cfg, key)
        require(v is None or (whole(v) and v >= 0), key, "a whole number >= 0", v)
    for key in positive_finite:
        v = getattr(cfg, key)
        require(v is None or positive(v), key, "a positive finite number", v)
    for key in fraction:
        v = getattr(cfg, key)
        require(v is None or (isinstance(v, (int, float)) and 0 <= v < 1), key, "a fraction in [0, 1)", v)


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check/convert ``value`` to the annotated type ``tp`` (int, float, str, bool, Optional,
    list/tuple of those, nested dataclass)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, found {value!r}")
        return from_dict(tp, value, where)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, found {value!r}")
        (item,) = typing.get_args(tp)[:1] or (Any,)
        items = [_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true/false, found {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{where}: expected an integer, found {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads "5e-4" (no dot) as a string
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{where}: expected a number, found {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return str(value)
        raise ConfigError(f"{where}: expected a string, found {value!r}")
    return value


def from_dict(cls: type[C], data: dict[str, Any], where: str = "") -> C:
    """Build ``cls`` from a (nested) dict; unknown keys and wrong types raise ``ConfigError``.
    A config class may translate keys of its earlier releases with a ``from_old_keys(data)``
    classmethod (so that the config.yaml of an older run still loads)."""
    if hasattr(cls, "from_old_keys"):
        data = cls.from_old_keys(dict(data))
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown key(s) {unknown}; known: {sorted(names)}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:  # a range check of the config: name the section
        raise ConfigError(f"{where}.{exc}" if where else str(exc)) from None


def apply_override(cfg: C, override: str) -> C:
    """Return a copy of ``cfg`` with one ``dotted.key=value`` override applied; the value is
    parsed as YAML (so ``3``, ``1e-3``, ``true``, ``null``, ``[1, 2]`` all work).

    A key must be a field of the config (or of its nested configs), except inside a free-form
    ``dict`` field (a pipeline's ``rl:`` section, say), which takes any key, new ones included:
    what reads that section checks its keys (``nbdi pipeline`` before any stage runs)."""
    if "=" not in override:
        raise ConfigError(f"override '{override}' must look like key=value")
    key, raw = override.split("=", 1)
    value = yaml.safe_load(raw) if raw.strip() else ""
    data = to_dict(cfg)
    node = data
    parts = key.strip().split(".")
    cls: Any = type(cfg)  # the dataclass whose fields ``node`` holds; None inside a free-form dict
    for p in parts[:-1]:
        if cls is None:
            node.setdefault(p, {})  # a free-form dict may gain a sub-section
        if not isinstance(node.get(p), dict):
            raise ConfigError(f"override '{override}': '{p}' is not a config section")
        tp = _hints(cls)[p] if cls is not None else None
        node = node[p]
        cls = tp if dataclasses.is_dataclass(tp) else None
    if cls is not None and parts[-1] not in node:
        raise ConfigError(f"override '{override}': unknown key '{key}'; known: {sorted(node)}")
    node[parts[-1]] = value
    return from_dict(type(cfg), data)


def yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML parse error on one line: what is wrong and where (PyYAML's message spans several)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"


def read_yaml_mapping(path: Path, what: str = "config file") -> dict:
    """The YAML mapping at ``path`` (an empty file: ``{}``), or a clear error naming the file,
    ``what`` it is and the problem."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({yaml_problem(exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, found {type(data).__name__}")
    return data


def load_config(cls: type[C], path: str | Path | None = None, overrides: Iterable[str] = ()) -> C:
    """Defaults of ``cls``, then the YAML file at ``path`` (if any), then ``overrides``."""
    cfg = cls()
    if path is not None:
        p = Path(path)
        data = read_yaml_mapping(p)
        try:
            cfg = from_dict(cls, {**to_dict(cfg), **data})
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None
    for o in overrides:
        cfg = apply_override(cfg, o)
    return cfg


def dump_config(cfg: Any) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def save_config(cfg: Any, path: str | Path) -> None:
    write_text_atomic(path, dump_config(cfg))
