"""The engine's errors: one base, a one-line message that names the problem and the remedy.

Every error the engine raises about the user's input is a :class:`PaperStrainError` (a
``ValueError``), so a shell catches them all with one ``except`` and shows the message as
it is. Those about one file or folder carry it as ``.path``.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "CornerError",
    "FileError",
    "FrameError",
    "LocalStrainError",
    "MachineError",
    "PaperStrainError",
    "PlateError",
    "RigError",
    "SyncError",
    "TensileError",
]


class PaperStrainError(ValueError):
    """The input cannot be used as given; the message is one line: problem and remedy.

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


class CornerError(PaperStrainError):
    """An ROI corner is not on a dot of the first frame."""


class FileError(PaperStrainError):
    """A file or folder cannot be used; the message is one line: file, problem, remedy."""


class FrameError(FileError):
    """A frame or sequence cannot be used; ``.path`` is the offending file or folder."""


class MachineError(FileError):
    """A machine export cannot be read; ``.path`` is the offending file."""


class SyncError(PaperStrainError):
    """Images cannot be timed or synchronised with the machine's log."""


class PlateError(PaperStrainError):
    """No chessboard, or not all of it, where one was expected."""


class RigError(PaperStrainError):
    """The plates or the log cannot be used as asked."""


class TensileError(PaperStrainError):
    """The data cannot give tensile properties."""


class LocalStrainError(PaperStrainError):
    """A grid node cannot be followed for its local strains."""
