"""The ROI of step 2: four corner dots inside the first frame, and the region they bound.

Coordinates are (row, col) px with integer values at pixel centres, so a frame of
M x N px holds the points ``0 <= row <= M - 1`` and ``0 <= col <= N - 1``: the bound
the engine refuses corners and forced nodes by, and the one napari's ROI label shows.
"""

from __future__ import annotations

import numpy as np
from skimage.draw import polygon

from napari_paperstrain.engine.grid import Corrections

__all__ = ["check_corners_inside", "check_forced_inside", "corner_outside", "roi_mask"]


def corner_outside(corners: np.ndarray, shape: tuple[int, ...]) -> int | None:
    """The index of the first corner off a frame of ``shape`` (rows, cols), or None.

    Parameters
    ----------
    corners : ndarray of shape (K, 2)
        Points (row, col) px; NaN counts as off the frame.
    shape : tuple of int
        The frame's (rows, cols, ...).

    Returns
    -------
    int or None
    """
    c = np.asarray(corners, float).reshape(-1, 2)
    rows, cols = shape[0], shape[1]
    inside = (c[:, 0] >= 0) & (c[:, 0] <= rows - 1) & (c[:, 1] >= 0) & (c[:, 1] <= cols - 1)
    off = np.flatnonzero(~inside)
    return int(off[0]) if off.size else None


def check_corners_inside(corners: np.ndarray, shape: tuple[int, ...]) -> None:
    """Refuse an ROI that is not 4 corners inside the frame, in one line.

    Parameters
    ----------
    corners : array-like of shape (4, 2)
        The ROI corners (row, col) px.
    shape : tuple of int
        The first frame's (rows, cols).

    Raises
    ------
    ValueError
        Not 4 points, or a corner off the frame.
    """
    c = np.asarray(corners, float)
    if c.shape != (4, 2):
        raise ValueError(f"the ROI needs 4 corners (row, col), got {c.shape[0]} points")
    # A NaN corner is order_corners' to refuse, as not a number rather than off the frame.
    k = corner_outside(np.where(np.isfinite(c), c, 0.0), shape)
    if k is not None:
        y, x = c[k]
        raise ValueError(
            f"ROI corner (row {y:.1f}, col {x:.1f}) is outside the {shape[0]} x {shape[1]} "
            "px (rows x cols) image; give corners in pixel (row, col) of the first frame"
        )


def check_forced_inside(corrections: Corrections, shape: tuple[int, ...]) -> None:
    """Refuse a forced position that is not a finite point of the first frame.

    Refinement cannot converge there, and the click would be kept as a valid marker off
    the image (or overflow the pixel indexing, for a huge one).

    Parameters
    ----------
    corrections : Corrections
        The corrections to check (only the forced nodes are).
    shape : tuple of int
        The first frame's (rows, cols).

    Raises
    ------
    ValueError
        For the first forced position off the frame (NaN included).
    """
    rows, cols = shape[0], shape[1]
    for r, c, y, x in corrections.forced:
        if corner_outside(np.array([y, x]), shape) is not None:
            raise ValueError(
                f"forced node (grid_row {r}, grid_col {c}) at (row {y:.6g}, col {x:.6g}) is "
                f"not inside the {rows} x {cols} px (rows x cols) first frame; place it on "
                f"its dot (row 0 to {rows - 1}, col 0 to {cols - 1}) or remove it from the "
                "corrections"
            )


def roi_mask(shape: tuple[int, int], corners: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Boolean mask of the quadrilateral ``corners`` grown by ``margin`` px.

    Parameters
    ----------
    shape : tuple of int
        The mask's (rows, cols).
    corners : ndarray of shape (4, 2)
        Ordered corners (row, col) px.
    margin : float
        How far to grow the quadrilateral outwards, in px (at its nearest corner).

    Returns
    -------
    ndarray of shape ``shape``, bool
    """
    c = np.asarray(corners, float)
    centre = c.mean(axis=0)
    grown = centre + (c - centre) * (1 + margin / max(np.linalg.norm(c - centre, axis=1).min(), 1))
    mask = np.zeros(shape, bool)
    rr, cc = polygon(grown[:, 0], grown[:, 1], shape)
    mask[rr, cc] = True
    return mask
