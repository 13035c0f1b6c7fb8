"""The load's direction from the mean strain tensor, and the grid's angle to it.

Eqs. 6 to 9 measure along the grid's lines. A grid printed or mounted at an angle to the
load then gives strains that mix the load's and the transverse direction: at 10, 30 and
45 degrees a paper of nu 0.3 reads nu 0.22, -0.10 and -1.00. The principal stretch of the
mean small-strain tensor (:func:`~.strain_tensor`, averaged over the grid) is the load's
direction in a tensile test; :func:`grid_load_angle` gives the grid's angle to it, and
:func:`load_axes_strains` the mean strains rotated onto it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from napari_paperstrain.engine.strain._strain import StrainResult

__all__ = ["ANGLE_WARNING_DEG", "GridLoadAngle", "grid_load_angle", "load_axes_strains"]

#: Above this angle between the grid and the principal stretch, a warning is given
#: (nu reads about 0.01 off at 2 degrees on a paper of nu 0.3).
ANGLE_WARNING_DEG = 2.0
#: Below this principal strain difference the principal direction is noise.
_MIN_STRAIN_DIFFERENCE = 1e-3


@dataclass(frozen=True)
class GridLoadAngle:
    """The grid's angle to the principal stretch.

    Attributes
    ----------
    angle_deg : float
        Signed angle (-45, 45] from the grid line nearest the principal stretch to it,
        degrees, positive from image x towards image y.
    load_theta : float
        The principal stretch's direction, radians from image x towards image y.
    load_along : {"x", "y"}
        The grid direction nearest the load: ``"y"`` along the grid's columns of dots
        (Sy), ``"x"`` along its rows (Sx).
    frame : int
        The frame whose mean tensor gave it (the largest principal strain difference).
    """

    angle_deg: float
    load_theta: float
    load_along: str
    frame: int


def _mean_tensor(strain: StrainResult) -> np.ndarray:
    """(F, 3): the grid-mean exx, eyy, exy of each frame (NaN where none is finite)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames with no valid node
        return np.stack(
            [np.nanmean(strain.tensor[k], axis=(1, 2)) for k in ("exx", "eyy", "exy")], -1
        )


def grid_load_angle(strain: StrainResult) -> GridLoadAngle | None:
    """The grid's angle to the principal stretch of the mean strain tensor.

    Parameters
    ----------
    strain : StrainResult
        The sequence's strains.

    Returns
    -------
    GridLoadAngle or None
        None when no frame's principal strains differ by 0.1 % (the direction is noise).
    """
    t = _mean_tensor(strain)
    diff = np.hypot(t[:, 0] - t[:, 1], 2 * t[:, 2])  # e1 - e2
    if not np.isfinite(diff).any() or np.nanmax(diff) < _MIN_STRAIN_DIFFERENCE:
        return None
    f = int(np.nanargmax(diff))
    exx, eyy, exy = t[f]
    theta = 0.5 * np.arctan2(2 * exy, exx - eyy)  # e1's direction, from x towards y
    # The grid's y direction: along a column of dots, between rows, in the first frame.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        dy, dx = np.nanmean(np.diff(strain.positions_mm[0], axis=0), axis=(0, 1))
    phi_y = np.arctan2(dy, dx)
    best = None
    for along, phi in (("y", phi_y), ("x", phi_y - np.pi / 2)):
        # Lines, not vectors: angles modulo 180 degrees, into (-90, 90].
        a = (theta - phi + np.pi / 2) % np.pi - np.pi / 2
        if best is None or abs(a) < abs(best[0]) - 1e-9:  # at 45 degrees: y, as eq. 9
            best = (a, along)
    return GridLoadAngle(float(np.degrees(best[0])), float(theta), best[1], f)


def load_axes_strains(strain: StrainResult, angle: GridLoadAngle) -> tuple[np.ndarray, np.ndarray]:
    """The mean strain tensor of each frame rotated onto the load's axes.

    Parameters
    ----------
    strain : StrainResult
        The sequence's strains.
    angle : GridLoadAngle
        What :func:`grid_load_angle` gave: the load's direction, fixed for the sequence.

    Returns
    -------
    mean_x, mean_y : ndarray of shape (F,)
        The mean normal strains along and across the load, in the slots of the grid
        direction nearest it: with ``angle.load_along == "y"``, ``mean_y`` is along the
        load and ``mean_x`` across it (as Sy and Sx of an aligned grid).
    """
    t = _mean_tensor(strain)
    c, s = np.cos(angle.load_theta), np.sin(angle.load_theta)
    along = t[:, 0] * c * c + t[:, 1] * s * s + 2 * t[:, 2] * s * c
    across = t[:, 0] * s * s + t[:, 1] * c * c - 2 * t[:, 2] * s * c
    return (across, along) if angle.load_along == "y" else (along, across)
