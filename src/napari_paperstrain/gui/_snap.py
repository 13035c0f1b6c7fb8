"""Where a grid point the user dropped belongs: the dot under it, found as the engine does.

The engine refines a hand-placed node from where it was put, and its sub-pixel search
reaches about a dot radius; a point dropped 3 px off a 5 px dot stays where it was,
and the tracker finds the real dot from frame 1 on (a false strain on its bases). So
the dropped point is first moved onto the strongest dot-filter response near it, then
refined, before it becomes a correction.
"""

from __future__ import annotations

import numpy as np

from napari_paperstrain.engine.detect import dot_kernel, filter_dots, refine_subpixel

__all__ = ["SNAP_REACH", "snap_to_dot"]

#: How far from the drop a dot is looked for, in pitches: within it lies one dot only.
SNAP_REACH = 0.4


def snap_to_dot(
    image: np.ndarray,
    point: np.ndarray,
    *,
    res_px_per_mm: float,
    dot_mm: float,
    pitch_mm: float,
) -> np.ndarray | None:
    """The sub-pixel centre of the dot nearest ``point``, or None if there is none.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The frame the point was placed on, grey in [0, 1], dark dots.
    point : ndarray of shape (2,)
        (row, col) px where the user dropped it.
    res_px_per_mm, dot_mm, pitch_mm : float
        RES, dot diameter and pitch, as the preview uses them.

    Returns
    -------
    ndarray of shape (2,) or None
        The refined centre, within :data:`SNAP_REACH` pitches of ``point``; None when
        the dot filter finds no dot there (paper, a gap in the grid) or the centre
        cannot be refined (a dot cut by the frame's edge).
    """
    pitch_px = res_px_per_mm * pitch_mm
    reach = SNAP_REACH * pitch_px
    kernel = dot_kernel(res_px_per_mm, dot_mm)
    pad = kernel.shape[0]
    p = np.asarray(point, float)
    lo = np.maximum(np.floor(p - reach).astype(int) - pad, 0)
    hi = np.minimum(np.ceil(p + reach).astype(int) + pad + 1, image.shape[:2])
    if np.any(hi - lo <= 2 * pad):
        return None  # off the frame
    crop = np.asarray(image[lo[0] : hi[0], lo[1] : hi[1]], float)
    response = filter_dots(crop, kernel)
    rr, cc = np.ogrid[lo[0] : hi[0], lo[1] : hi[1]]
    near = np.hypot(rr - p[0], cc - p[1]) <= reach
    if not near.any():
        return None
    masked = np.where(near, response, -np.inf)
    k = np.unravel_index(int(np.argmax(masked)), masked.shape)
    if not masked[k] > 0:
        return None  # the zero-DC filter is positive on dots only
    start = np.array([[k[0] + lo[0], k[1] + lo[1]]], float)
    refined, ok, _ = refine_subpixel(image, start, 0.5 * dot_mm * res_px_per_mm, pitch_px)
    if not ok[0] or np.hypot(*(refined[0] - p)) > reach:
        return None
    return refined[0]
