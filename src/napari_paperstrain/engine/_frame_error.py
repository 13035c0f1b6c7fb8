"""What every frame reader shares: the grey weights and the one-line :class:`FrameError`."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["GREY_WEIGHTS", "FrameError"]

GREY_WEIGHTS: tuple[float, float, float] = (0.2126, 0.7152, 0.0722)  # R, G, B (Rec. 709)


class FrameError(ValueError):
    """A frame or sequence cannot be used; the message is one line: file, problem, remedy.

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


def _fail(path: Path, text: str) -> FrameError:
    return FrameError(f"{path.name}: {text}", path)
