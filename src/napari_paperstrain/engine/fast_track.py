"""Tracking without a full search: refine every node from its prediction, then confirm it.

In a tensile test the grid moves smoothly, so a node's constant-velocity prediction
(:func:`.track.predict_positions`) lies within a few hundredths of a pixel of its dot,
well inside the basin of the sub-pixel refinement. Filtering the whole ROI and finding
every local maximum (the search of :func:`.track.track_frame`, ~15 Mpx at full size)
then only re-finds what the prediction already knows. Here each node is refined from its
prediction directly, and the frame is accepted only if every node is confirmed by the
tests the full search would apply:

* refinement converged, at most a quarter of a dot radius from the prediction (so it
  is the dot the nearest-maximum rule would pick: dots are a pitch apart);
* the dot filter of eq. 3, evaluated only at the node (a direct sum over one kernel
  window: far cheaper than an FFT of the ROI for a few hundred points), reaches the
  sequence's threshold, as the local maximum of the full search must;
* its strength relative to the first frame passes the same test as in the full search.

Otherwise (a node lost, a jump, a dot hidden by dust) the caller runs the full search
with its recovery logic. The centres accepted here are the refinement's fixed points,
which do not depend on where Newton's method started: the positions the full search
returns, to the ~1e-5 px that the refinement's stopping rule leaves.
"""

from __future__ import annotations

import numpy as np

from .dots import dot_kernel, filter_at, refine_subpixel
from .track import MIN_RELATIVE_STRENGTH, TrackState, predict_positions

__all__ = ["track_predicted"]

# Largest accepted move from the prediction, in dot radii.
MAX_MOVE_RADII = 0.25


def track_predicted(
    image: np.ndarray,
    state: TrackState,
    res_px_per_mm: float,
    dot_mm: float,
    pitch_mm: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Every node of a new frame refined from its prediction, or None if one fails.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The new grey frame.
    state : TrackState
        Positions of the previous frames, reference strengths and the threshold.
    res_px_per_mm, dot_mm, pitch_mm : float
        RES, dot diameter and pitch, as for the first frame.

    Returns
    -------
    (positions, valid, strength) or None
        As :func:`.track.track_frame`, with every node valid; None when any node is
        not confirmed, so that the full search decides.
    """
    if not np.isfinite(state.threshold) or getattr(state, "reference_asymmetry", None) is not None:
        # No threshold yet, or a dot-shape check asked for: the full search applies them.
        return None
    pitch_px = res_px_per_mm * pitch_mm
    radius = 0.5 * dot_mm * res_px_per_mm
    pred = predict_positions(state)
    flat = pred.reshape(-1, 2)
    if not np.isfinite(flat).all():
        return None
    pos, ok, strength = refine_subpixel(image, flat, radius, pitch_px)
    if not ok.all() or (np.hypot(*(pos - flat).T) > MAX_MOVE_RADII * radius).any():
        return None
    response = filter_at(image, np.round(pos).astype(int), dot_kernel(res_px_per_mm, dot_mm))
    if not (response >= state.threshold).all():
        return None
    ratio = strength / state.reference_strength.reshape(-1)
    if (
        not np.isfinite(ratio).all()
        or not (ratio >= MIN_RELATIVE_STRENGTH * np.median(ratio)).all()
    ):
        return None
    shape = pred.shape[:2]
    return pos.reshape(pred.shape), np.ones(shape, bool), strength.reshape(shape)
