"""What every frame reader shares: the grey weights and the one-line :class:`FrameError`."""

from __future__ import annotations

from pathlib import Path

from ._errors import FileError

__all__ = ["GREY_WEIGHTS", "FrameError"]

GREY_WEIGHTS: tuple[float, float, float] = (0.2126, 0.7152, 0.0722)  # R, G, B (Rec. 709)


class FrameError(FileError):
    """A frame or sequence cannot be used; the message is one line: file, problem, remedy.

    ``.path`` is the offending file or folder (a Path, or None).
    """


def _fail(path: Path, text: str) -> FrameError:
    return FrameError(f"{path.name}: {text}", path)
