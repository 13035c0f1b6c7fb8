"""Tracking by hand in the engine tests: the Tracker stepped through frames, as the pipeline does.

Kept apart from :func:`~napari_paperstrain.engine._pipeline.iter_analyze` on purpose: the
tests compare its positions and report with the pipeline's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from napari_paperstrain.engine import FirstFrame, Parameters, setup_first_frame
from napari_paperstrain.engine.track import Tracker, TrackReport


def params_of(seq) -> Parameters:
    """The parameters of a generated sequence: its resolution, dot size and pitch."""
    return Parameters(res_px_per_mm=seq.res_px_per_mm, dot_mm=seq.dot_mm, pitch_mm=seq.pitch_mm)


def track_frames(
    frames: Sequence[np.ndarray], corners: np.ndarray, params: Parameters
) -> tuple[np.ndarray, np.ndarray, np.ndarray, TrackReport, FirstFrame]:
    """Set up the first frame, then step a :class:`Tracker` through the others.

    Returns
    -------
    tuple
        Positions (F, R, C, 2), validity (F, R, C), strength (F, R, C), the closed
        report and the first frame.
    """
    first = setup_first_frame(frames[0], corners, params)
    a = first.assignment
    tracker = Tracker.from_first_frame(first, params.pitch_mm, frames[0])
    steps = [tracker.step(frame) for frame in frames[1:]]
    positions = np.stack([a.positions] + [s[0] for s in steps])
    valid = np.stack([a.valid] + [s[1] for s in steps])
    strength = np.stack([first.strength] + [s[2] for s in steps])
    return positions, valid, strength, tracker.close(), first
