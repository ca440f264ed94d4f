"""The one error type of the dataset layer.

A ``DatasetError`` message always says *where* (file, and key or episode when known) and
*what* (what was expected and what was found), so the command line can print it as is.
"""

from __future__ import annotations

import os


class DatasetError(ValueError):
    """Bad or unreadable demonstration data. The message names the file, the key and the problem."""

    def __init__(
        self,
        problem: str,
        *,
        path: str | os.PathLike | None = None,
        key: str | None = None,
        episode: int | None = None,
    ):
        where = []
        if path is not None:
            where.append(str(path))
        if episode is not None:
            where.append(f"episode {episode}")
        if key is not None:
            where.append(f"key '{key}'")
        self.path, self.key, self.episode, self.problem = path, key, episode, problem
        super().__init__(f"{': '.join(where)}: {problem}" if where else problem)
