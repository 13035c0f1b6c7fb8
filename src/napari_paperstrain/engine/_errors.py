"""The base of the engine's errors about one file: a one-line message and the file."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["FileError"]


class FileError(ValueError):
    """A file or folder cannot be used; the message is one line: file, problem, remedy.

    Parameters
    ----------
    message : str
        Collapsed to one line.
    path : str or os.PathLike, optional
        The offending file or folder, kept as ``.path`` (a Path, or None).
    """

    def __init__(self, message: str, path: str | os.PathLike[str] | None = None) -> None:
        super().__init__(" ".join(str(message).split()))
        self.path = None if path is None else Path(path)
