"""The noise floor from the fixed plate: a rigid board that must neither move nor strain.

The camera's motion is fitted to the fixed plate's corners (:meth:`.PlateTrack.motions`);
whatever is left of the corners' motion after that fit is the corners' noise, and the
board's apparent strain (the change of its extent along and across the tensile direction,
frame 0's image rows and columns) is the strain noise over the board's length.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from napari_paperstrain.engine.rig._plates import PlateTrack
from napari_paperstrain.engine.strain import NoiseFloor

__all__ = ["plate_noise"]


def _apply(transform: object, points: np.ndarray) -> np.ndarray:
    m = np.asarray(getattr(transform, "params", transform), dtype=float)
    flat = points.reshape(-1, 2)
    return (flat @ m[:2, :2].T + m[:2, 2]).reshape(points.shape)


def _extent(corners: np.ndarray, axis: int) -> float:
    """Distance (px) between the mean of the first and the last line of corners."""
    lines = corners.reshape(corners.shape[0], corners.shape[1], 2)
    first = np.take(lines, 0, axis=axis)
    last = np.take(lines, -1, axis=axis)
    return float(np.linalg.norm(np.nanmean(last, axis=0) - np.nanmean(first, axis=0)))


def plate_noise(fixed: PlateTrack, camera: Sequence, px_per_mm: float) -> NoiseFloor | None:
    """The noise floor the fixed plate shows once the camera's motion is removed.

    Parameters
    ----------
    fixed : PlateTrack
        The fixed plate's corners per frame.
    camera : sequence of transforms
        Its fitted motion from frame 0 to each frame (removed from the sample's markers).
    px_per_mm : float
        The scale, px per mm (the sample's).

    Returns
    -------
    NoiseFloor or None
        RMS residual of every corner after the fitted motion (um) and the board's apparent
        strain along (rows) and across (columns) (microstrain) over frames 1 onwards;
        None with fewer than 2 frames where every corner was found.
    """
    c0 = fixed.corners[0]
    whole = [f for f in range(1, len(fixed.corners)) if fixed.valid[f].all()]
    if not fixed.valid[0].all() or not whole:
        return None
    residual, strain_y, strain_x = [], [], []
    length_y, length_x = _extent(c0, 0), _extent(c0, 1)
    for f in whole:
        predicted = _apply(camera[f], c0)
        residual.append(fixed.corners[f] - predicted)
        back = _apply(np.linalg.inv(np.asarray(getattr(camera[f], "params", camera[f]))),
                      fixed.corners[f])  # fmt: skip
        strain_y.append(_extent(back, 0) / length_y - 1.0)
        strain_x.append(_extent(back, 1) / length_x - 1.0)
    r = np.asarray(residual)
    return NoiseFloor(
        source="fixed plate",
        frames=len(whole) + 1,
        position_um=1000.0 * float(np.sqrt(np.mean(r * r))) / px_per_mm,
        strain_y_microstrain=1e6 * float(np.sqrt(np.mean(np.square(strain_y)))),
        strain_x_microstrain=1e6 * float(np.sqrt(np.mean(np.square(strain_x)))),
        length_mm=length_y / px_per_mm,
    )
