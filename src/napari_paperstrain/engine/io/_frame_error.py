"""What every frame reader shares: the grey weights and the one-line :class:`FrameError`."""

from __future__ import annotations

from pathlib import Path

from napari_paperstrain.engine._errors import FrameError

__all__ = ["GREY_WEIGHTS"]

#: R, G, B weights of a grey level (Rec. 709 luminance), for every RAW route.
GREY_WEIGHTS: tuple[float, float, float] = (0.2126, 0.7152, 0.0722)  # R, G, B (Rec. 709)


def frame_error(path: Path, text: str) -> FrameError:
    return FrameError(f"{path.name}: {text}", path)
