"""Tracking: match each grid node of a new frame near its predicted position (section 2.2).

"In subsequent images the local maxima are matched to the already found grid in the
previous image." A node's prediction is its previous position plus its previous motion
(constant velocity), so steady stretching does not eat into the half-pitch matching
radius; a node lost in the previous frame is predicted from a smooth fit of its
neighbours' positions instead of its own stale one. Each node takes the nearest local
maximum closer than half a pitch to its prediction, and is then refined to sub-pixel.
A node with no maximum there, whose refinement fails, or whose dot is much weaker than
in the first frame (a fibre across it, dust, a tear) is flagged invalid for that frame:
its position is NaN, never silently moved to a neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dots import default_threshold, dot_kernel, filter_dots, find_maxima, refine_subpixel
from .grid import _nearest_unique, _quadratic_design

__all__ = ["TrackState", "predict_positions", "track_frame"]

# A dot whose correlation strength, relative to its first-frame value, falls below this
# fraction of the frame's typical ratio is not trusted: dust or a tear hides part of it.
MIN_RELATIVE_STRENGTH = 0.5


@dataclass
class TrackState:
    """What tracking carries from one frame to the next."""

    previous: np.ndarray
    before_previous: np.ndarray | None
    reference_strength: np.ndarray
    threshold: float


def predict_positions(state: TrackState) -> np.ndarray:
    """Predicted (R, C, 2) positions of every node in the next frame.

    Valid nodes move on with their last velocity; lost nodes take the value of a
    quadratic fit (in grid indices) of the valid predictions, i.e. their neighbours'
    motion.
    """
    prev = state.previous
    pred = prev.copy()
    if state.before_previous is not None:
        velocity = prev - state.before_previous
        ok = np.isfinite(velocity).all(axis=-1)
        pred[ok] += velocity[ok]
    n_rows, n_cols = prev.shape[:2]
    good = np.isfinite(pred).all(axis=-1)
    if not good.all():
        rr, cc = np.mgrid[0:n_rows, 0:n_cols]
        design = _quadratic_design(
            rr.ravel() / max(n_rows - 1, 1), cc.ravel() / max(n_cols - 1, 1)
        )
        flat = pred.reshape(-1, 2)
        use = good.ravel()
        if use.sum() >= design.shape[1]:
            coef, *_ = np.linalg.lstsq(design[use], flat[use], rcond=None)
            flat[~use] = design[~use] @ coef
    return pred


def track_frame(
    image: np.ndarray,
    state: TrackState,
    res_px_per_mm: float,
    dot_mm: float,
    pitch_mm: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Find every node of the grid in a new frame.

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
    positions : ndarray of shape (R, C, 2)
        NaN where the node was not found.
    valid : ndarray of shape (R, C), bool
    strength : ndarray of shape (R, C)
    """
    pitch_px = res_px_per_mm * pitch_mm
    radius = 0.5 * dot_mm * res_px_per_mm
    pred = predict_positions(state)
    shape = pred.shape[:2]
    flat_pred = pred.reshape(-1, 2)
    out = np.full_like(flat_pred, np.nan)
    strength = np.zeros(len(flat_pred))
    known = np.isfinite(flat_pred).all(axis=1)
    if not known.any():
        return out.reshape(pred.shape), np.zeros(shape, bool), strength.reshape(shape)
    kernel = dot_kernel(res_px_per_mm, dot_mm)
    pad = kernel.shape[0] + int(pitch_px)
    lo = np.maximum(np.floor(flat_pred[known].min(axis=0)).astype(int) - pad, 0)
    hi = np.minimum(np.ceil(flat_pred[known].max(axis=0)).astype(int) + pad + 1, image.shape)
    crop = image[lo[0] : hi[0], lo[1] : hi[1]]
    response = filter_dots(crop, kernel)
    threshold = state.threshold
    if not np.isfinite(threshold):
        threshold = default_threshold(response, pitch_px)
    maxima = find_maxima(response, threshold, int(0.35 * pitch_px)) + lo
    owner = _nearest_unique(flat_pred[known], maxima.astype(float), 0.5 * pitch_px)
    idx = np.flatnonzero(known)[owner >= 0]
    if len(idx):
        pos, ok, st = refine_subpixel(image, maxima[owner[owner >= 0]], radius, pitch_px)
        out[idx[ok]] = pos[ok]
        strength[idx] = st
    ratio = strength / state.reference_strength.reshape(-1)
    found = np.isfinite(out).all(axis=1) & np.isfinite(ratio)
    # Relative to the frame's typical ratio, so that a global change of light or
    # exposure does not flag every marker, only the dots that faded on their own.
    typical = np.median(ratio[found]) if found.any() else 1.0
    weak = ~(ratio >= MIN_RELATIVE_STRENGTH * typical)
    out[weak] = np.nan
    valid = np.isfinite(out).all(axis=1)
    return out.reshape(pred.shape), valid.reshape(shape), strength.reshape(shape)
