"""Frames in the tests: generated frames written as a camera would, and checks of read ones."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest
import tifffile

from napari_paperstrain.engine import FrameError


def write_tiffs(frames: Iterable[np.ndarray], folder: Path, name: str = "IMG_{}.tif") -> Path:
    """Frames in [0, 1] as 16-bit TIFFs in ``folder`` (made if missing), as a camera stores them.

    Parameters
    ----------
    frames : iterable of ndarray
        Grey frames with values in [0, 1].
    folder : Path
        Where to write them.
    name : str
        The file name, formatted with the frame's number counted from 1.

    Returns
    -------
    Path
        ``folder``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(frames):
        tifffile.imwrite(folder / name.format(i + 1), np.round(frame * 65535).astype(np.uint16))
    return folder


def assert_frame(frame: np.ndarray, shape: tuple[int, int]) -> None:
    """``frame`` is a finite, not flat, float32 frame in [0, 1] of ``shape``."""
    assert frame.dtype == np.float32
    assert frame.shape == shape
    assert np.isfinite(frame).all()
    assert 0.0 <= frame.min() < frame.max() <= 1.0


def assert_one_line(exc: pytest.ExceptionInfo[FrameError], name: str) -> None:
    """The error's message is one line naming ``name``."""
    message = str(exc.value)
    assert "\n" not in message and "\r" not in message
    assert name in message
