"""The format registry: what a reader of one demonstration format provides (:class:`Format`),
the stream of episodes it returns (:class:`EpisodeSource`), and ``register_format``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping

Triple = tuple[Mapping[str, Any], Mapping[str, Any], Mapping[str, Any]]


@dataclass
class EpisodeSource:
    """A stream of episodes read from some format."""

    attrs: dict[str, Any]
    num_episodes: int | None
    episodes: Iterator[Triple]
    path: str = ""


@dataclass(frozen=True)
class Format:
    name: str
    description: str
    detect: Callable[[str], bool]
    read: Callable[..., EpisodeSource]
    aliases: tuple[str, ...] = field(default_factory=tuple)
    # diagnose(path): for a file ``detect`` refused, the problem if it resembles this format (a
    # missing key), else None; named in "format not recognised"
    diagnose: Callable[[str], str | None] | None = None


FORMATS: dict[str, Format] = {}


def register_format(fmt: Format) -> Format:
    FORMATS[fmt.name] = fmt
    return fmt
