"""Tracking without a full search: refine every node from its prediction, then confirm it.

In a tensile test the grid moves smoothly, so a node's constant-velocity prediction
(:meth:`.track.Tracker.predict`) lies within a few hundredths of a pixel of its dot,
well inside the basin of the sub-pixel refinement. Filtering the whole ROI and finding
every local maximum (the search of :func:`.track.match_frame`, ~15 Mpx at full size)
then only re-finds what the prediction already knows. Here each node is refined from its
prediction directly, and confirmed only if it passes the tests the full search would
apply:

* refinement converged, at most a quarter of a dot radius from the prediction (so it
  is the dot the nearest-maximum rule would pick: dots are a pitch apart);
* the dot filter of eq. 3, evaluated only at the node (a direct sum over one kernel
  window: far cheaper than an FFT of the ROI for a few hundred points), reaches the
  sequence's threshold, as the local maximum of the full search must;
* its strength relative to the first frame passes the same test as in the full search.

A node not confirmed (lost, jumped, hidden by dust) is left to a search:
:func:`refine_confirmed` gives the verdict node by node, so that :class:`~.track.Tracker`
takes the fast path over the nodes it saw in the previous frame, searches windows around
the few it lost and runs the full search when many fail (:mod:`._fast`).
The centres accepted here are the refinement's fixed points, which do not depend on where
Newton's method started: the positions the full search returns, to the ~1e-5 px that
the refinement's stopping rule leaves.
"""

from __future__ import annotations

import numpy as np

from napari_paperstrain.engine._params import DotGeometry
from napari_paperstrain.engine.detect import dot_kernel, filter_at, refine_subpixel
from napari_paperstrain.engine.track._search import MIN_RELATIVE_STRENGTH

__all__ = ["refine_confirmed"]

# Largest accepted move from the prediction, in dot radii.
MAX_MOVE_RADII = 0.25


def refine_confirmed(
    image: np.ndarray,
    predicted: np.ndarray,
    reference_strength: np.ndarray,
    *,
    dots: DotGeometry,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes refined from their predictions, each confirmed or not by the search's tests.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The new grey frame.
    predicted : ndarray of shape (K, 2)
        Finite predicted (row, col) of the nodes to refine.
    reference_strength : ndarray of shape (K,)
        Their first-frame strengths.
    dots : DotGeometry
        RES, pitch and dot size of the first frame, and the sequence's threshold on the
        dot-filtered image.

    Returns
    -------
    positions : ndarray of shape (K, 2)
        Refined (row, col); NaN where refinement failed.
    confirmed : ndarray of shape (K,), bool
        Converged near the prediction, above the threshold, and not much weaker than the
        other confirmed nodes relative to the first frame.
    strength : ndarray of shape (K,)
        Each node's dot strength (:func:`~.detect.refine_subpixel`).
    """
    threshold = dots.threshold
    res_px_per_mm, dot_mm, pitch_mm = dots.res_px_per_mm, dots.dot_mm, dots.pitch_mm
    pitch_px = res_px_per_mm * pitch_mm
    radius = 0.5 * dot_mm * res_px_per_mm
    flat = np.asarray(predicted, float).reshape(-1, 2)
    pos, ok, strength = refine_subpixel(image, flat, radius, pitch_px)
    with np.errstate(invalid="ignore"):
        ok &= np.hypot(*(pos - flat).T) <= MAX_MOVE_RADII * radius
    if ok.any():
        kernel = dot_kernel(res_px_per_mm, dot_mm)
        response = filter_at(image, np.round(pos[ok]).astype(int), kernel)
        ok[np.flatnonzero(ok)] = response >= threshold
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = strength / np.asarray(reference_strength, float).reshape(-1)
    ok &= np.isfinite(ratio)
    if ok.any():
        # Relative to the frame's typical ratio, as the full search (a change of light
        # dims every dot alike).
        ok &= ratio >= MIN_RELATIVE_STRENGTH * np.median(ratio[ok])
    return pos, ok, strength
