"""Gaps in the numbering of a sequence's files: a frame missing in the middle.

A camera numbers its files (``IMG_0041.CR2``, ``IMG_0042.CR2`` ...). A file missing from
the folder is not an error the frames themselves can show: the sequence simply goes on
one frame further, and the machine log or the frame rate no longer line up with the
frame index. :func:`numbering_gaps` finds such jumps so that the user is told.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["numbering_gaps"]

_NUMBER = re.compile(r"^(.*?)(\d+)(\D*)$")


def numbering_gaps(
    paths: Sequence[str | os.PathLike[str]],
) -> list[tuple[Path, Path, int]]:
    """Consecutive files whose frame numbers jump by more than the sequence's step.

    Parameters
    ----------
    paths : sequence of path-like
        The frame files, in sequence order.

    Returns
    -------
    list of (before, after, missing)
        The file before and after each jump and how many frames are missing there.
        Empty when the names do not share one numbering pattern (same text before and
        after the last number), as then there is no numbering to check.
    """
    paths = [Path(p) for p in paths]
    parts = [_NUMBER.match(p.stem) for p in paths]
    if len(paths) < 3 or not all(parts):
        return []
    if (
        len(
            {(m.group(1), m.group(3), p.suffix.lower()) for m, p in zip(parts, paths, strict=True)}
        )
        != 1
    ):
        return []
    numbers = np.array([int(m.group(2)) for m in parts])
    steps = np.diff(numbers)
    if (steps <= 0).any():
        return []
    # Cameras may keep every k-th frame: the usual step is the median, not 1.
    step = int(np.median(steps))
    return [
        (paths[i], paths[i + 1], max(1, round(s / step) - 1))
        for i, s in enumerate(steps)
        if s > step
    ]
