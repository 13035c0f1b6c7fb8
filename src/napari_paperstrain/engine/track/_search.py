"""Tracking: match each grid node of a new frame near its predicted position (section 2.2).

"In subsequent images the local maxima are matched to the already found grid in the
previous image." A node's prediction (:meth:`~.track.Tracker.predict`) is its previous
position plus its previous motion (constant velocity), so steady stretching does not eat
into the half-pitch matching radius; a lost node is predicted where it was last seen
plus the displacement its neighbours made since, not at its stale position. Each node
takes the nearest local maximum closer than half a pitch to its prediction, and is then
refined to sub-pixel. A node with no maximum there, whose refinement fails, whose dot is
much weaker than in the first frame (dust, a tear) or, given the first frame's dot
shapes, no longer symmetric (a fibre across it) is flagged invalid for that frame: its
position is NaN, never silently moved to a neighbour.

When the predictions miss (most nodes unmatched; all offset the same way by more than
a fifth of a pitch: the camera was bumped; or neighbours offset differently by a
quarter pitch: frames of a tensile test were skipped and part of the grid took its
neighbours' dots), the whole grid is re-registered first (:mod:`._registration`), then
matched node by node.

:class:`~.track.Tracker`, which ``analyze`` runs, calls :func:`match_frame` and
:func:`distrusted` each frame, with a memory (gaps, texture, the break) and flags
(:class:`~.track.MarkerFlag`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from napari_paperstrain.engine._params import DotGeometry
from napari_paperstrain.engine.detect import (
    default_threshold,
    dot_kernel,
    filter_dots,
    find_maxima,
    refine_subpixel,
)
from napari_paperstrain.engine.grid import nearest_unique
from napari_paperstrain.engine.track._registration import (
    Registration,
    apply_affine,
    register_pattern,
)
from napari_paperstrain.engine.track._trust import dot_asymmetry, link_excess

__all__ = ["FrameMatch", "distrusted", "match_frame"]

# A dot whose correlation strength, relative to its first-frame value, falls below this
# fraction of the frame's typical ratio is not trusted: dust or a tear hides part of it.
MIN_RELATIVE_STRENGTH = 0.5
# A dot whose asymmetry (quality.dot_asymmetry) grew by more than this since the first
# frame is not trusted: something lies across it. Clean dots change by at most 0.012
# (demo paper, noise 0.01, 0 to 4 % strain); a thin fibre across a dot adds ~0.13.
MAX_ASYMMETRY_GROWTH = 0.05
# Re-register the whole grid when fewer than this fraction of the nodes found a maximum,
# or when their median offset from the predictions exceeds this fraction of a pitch.
MIN_MATCHED_FRACTION = 0.8
MAX_COHERENT_OFFSET = 0.2
#: Largest frame-to-frame jump searched by re-registration, pitches.
MAX_JUMP_PITCHES = 6.0


@dataclass(frozen=True)
class FrameMatch:
    """One frame matched to the grid, before the strength and shape checks (flat nodes).

    Attributes
    ----------
    positions : ndarray of shape (K, 2)
        Refined (row, col), NaN where no maximum was found or refinement failed.
    strength : ndarray of shape (K,)
        Dot depth (:func:`~.detect.refine_subpixel`'s strength). :func:`match_frame`
        and :func:`~.track.fast_match` fill it with 0, not NaN, where no dot was
        refined (nodes not tracked, or with no maximum near their prediction); where
        refinement was tried but failed it holds the last step's strength, so test
        ``positions``, not ``strength``, to know which nodes were found.
    asymmetry : ndarray of shape (K,)
        :func:`~.track.dot_asymmetry`; NaN where not found (no maximum, or refinement
        failed).
    registration : Registration or None
        The whole-grid registration, when the predictions missed.
    maxima : ndarray of shape (L, 2)
        The local maxima searched (for the next frame's texture points).
    threshold : float
        The threshold used on the filtered image.
    """

    positions: np.ndarray
    strength: np.ndarray
    asymmetry: np.ndarray
    registration: Registration | None
    maxima: np.ndarray
    threshold: float


def maxima_near(
    image: np.ndarray,
    nodes: np.ndarray,
    pad: int,
    kernel: np.ndarray,
    threshold: float,
    pitch_px: float,
) -> tuple[np.ndarray, float]:
    """Local maxima of the dot-filtered image over the nodes' bounding box grown by ``pad``."""
    lo = np.maximum(np.floor(nodes.min(axis=0)).astype(int) - pad, 0)
    hi = np.minimum(np.ceil(nodes.max(axis=0)).astype(int) + pad + 1, image.shape)
    if np.any(hi <= lo):
        return np.zeros((0, 2), int), threshold
    response = filter_dots(image[lo[0] : hi[0], lo[1] : hi[1]], kernel)
    if not np.isfinite(threshold):
        threshold = default_threshold(response, pitch_px)
    return find_maxima(response, threshold, int(0.35 * pitch_px)) + lo, threshold


def _offsets_split(
    pred: np.ndarray,
    known: np.ndarray,
    hit: np.ndarray,
    offset: np.ndarray,
    grid_shape: tuple[int, int] | None,
    pitch_px: float,
) -> bool:
    """Whether neighbouring nodes took maxima offset differently by over a quarter pitch.

    Paper deforms smoothly, so the offsets from the predictions vary smoothly over the
    grid. A line of neighbours whose offsets differ by a quarter pitch means part of the
    grid took the neighbouring dots: the motion since the last frame was larger than
    half a pitch there (frames skipped in a tensile test). One wrong node (a fibre)
    breaks at most 4 links, so more than that, and more than 1 % of them, are needed.
    """
    if grid_shape is None:
        return False
    found = np.full((len(pred), 2), np.nan)
    found[np.flatnonzero(known)[hit]] = pred[known][hit] + offset
    ok = np.isfinite(found).all(axis=1).reshape(grid_shape)
    grid = (*grid_shape, 2)
    # Links join consecutive matched nodes, so a node lost between two that took
    # different dots (both claimed one maximum) does not hide the split.
    excess = [link_excess(pred.reshape(grid), found.reshape(grid), ok, a)[3] for a in (0, 1)]
    excess = np.concatenate(excess)
    split = int((excess > 0.25 * pitch_px).sum())
    return split > max(4, 0.01 * len(excess))


def consistent_moves(moves: np.ndarray, ok: np.ndarray, pitch_px: float) -> np.ndarray:
    """Which matched dots moved like the rest, off the common move by a few robust sigmas.

    Predictions are good to a fraction of a pixel, so a maximum a quarter pitch off its
    prediction while the grid moved as predicted is a fibre beside a dot that faded, not
    the dot. The gate follows the spread of the moves (a first tracked frame, without a
    velocity yet, or skipped frames spread them over a large fraction of a pitch).
    """
    keep = ok.copy()
    if ok.sum() < 3:
        return keep
    off = moves - np.median(moves[ok], axis=0)
    dist = np.hypot(*off.T)
    sigma = 1.4826 * np.median(dist[ok])
    gate = np.clip(6.0 * sigma, 0.2 * pitch_px, 0.5 * pitch_px)
    return keep & (dist <= gate)


def match_frame(
    image: np.ndarray,
    predicted: np.ndarray,
    *,
    dots: DotGeometry,
    texture: Callable[[np.ndarray], float] | None = None,
    force_registration: bool = False,
    grid_shape: tuple[int, int] | None = None,
) -> FrameMatch:
    """Match the predicted nodes to the dots of a new frame, re-registering if needed.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The new frame, grey in [0, 1].
    predicted : ndarray of shape (K, 2)
        Predicted (row, col) of each node, NaN for nodes not tracked.
    dots : DotGeometry
        RES, pitch and dot size, and the threshold on the filtered image (NaN or inf for
        :func:`~napari_paperstrain.engine.detect.default_threshold`).
    texture : callable, optional
        ``texture(affine) -> similarity`` for :func:`~.track.register_pattern`.
    force_registration : bool
        Re-register even when the predictions look right (the texture says otherwise).
    grid_shape : (R, C), optional
        The grid's shape (``predicted`` is its nodes, row by row): turns on the check
        that neighbouring nodes moved alike.

    Returns
    -------
    FrameMatch
        Positions NaN where no maximum lies within half a pitch of the (re-registered)
        prediction or refinement failed; strength 0 where no dot was refined.
    """
    res_px_per_mm, dot_mm, pitch_mm = dots.res_px_per_mm, dots.dot_mm, dots.pitch_mm
    threshold = dots.threshold
    pitch_px = res_px_per_mm * pitch_mm
    radius = 0.5 * dot_mm * res_px_per_mm
    pred = np.asarray(predicted, float).reshape(-1, 2)
    k = len(pred)
    out = np.full((k, 2), np.nan)
    strength = np.zeros(k)
    asym = np.full(k, np.nan)
    known = np.isfinite(pred).all(axis=1)
    if not known.any():
        return FrameMatch(out, strength, asym, None, np.zeros((0, 2), int), threshold)
    kernel = dot_kernel(res_px_per_mm, dot_mm)
    pad = kernel.shape[0] + int(pitch_px)
    maxima, threshold = maxima_near(image, pred[known], pad, kernel, threshold, pitch_px)
    half = 0.5 * pitch_px
    owner = nearest_unique(pred[known], maxima.astype(float), half)
    hit = owner >= 0
    offset = maxima[owner[hit]] - pred[known][hit]
    coherent = np.hypot(*np.median(offset, axis=0)) if hit.any() else np.inf
    registration = None
    if (
        force_registration
        or hit.mean() < MIN_MATCHED_FRACTION
        or coherent > MAX_COHERENT_OFFSET * pitch_px
        or _offsets_split(pred, known, hit, offset, grid_shape, pitch_px)
    ):
        reach = int(np.ceil(MAX_JUMP_PITCHES * pitch_px))
        wide, _ = maxima_near(image, pred[known], pad + reach, kernel, threshold, pitch_px)
        registration = register_pattern(pred[known], wide, pitch_px, reach, texture)
        maxima = wide
        pred = pred.copy()
        pred[known] = apply_affine(registration.affine, pred[known])
        owner = nearest_unique(pred[known], maxima.astype(float), half)
        hit = owner >= 0
    idx = np.flatnonzero(known)[hit]
    if len(idx):
        pos, ok, st = refine_subpixel(image, maxima[owner[hit]], radius, pitch_px)
        ok &= consistent_moves(pos - pred[idx], ok, pitch_px)
        out[idx[ok]] = pos[ok]
        strength[idx] = st
        asym[idx[ok]] = dot_asymmetry(image, pos[ok], radius, st[ok])
    return FrameMatch(out, strength, asym, registration, maxima, threshold)


def distrusted(
    match: FrameMatch,
    reference_strength: np.ndarray,
    reference_asymmetry: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Which found nodes lose their dot's trust: (weak, asymmetric) bool arrays of shape (K,).

    ``weak``: the strength relative to the first frame falls below
    :data:`MIN_RELATIVE_STRENGTH` of the frame's typical ratio (relative to the frame,
    so that a global change of light does not flag every marker). ``asymmetric``: the
    dot's asymmetry grew by more than :data:`MAX_ASYMMETRY_GROWTH` since the first frame.

    Parameters
    ----------
    match : FrameMatch
        The frame's match (positions, strength, asymmetry per node).
    reference_strength : ndarray of shape (K,) or (R, C)
        Each node's strength in the first frame.
    reference_asymmetry : ndarray of shape (K,) or (R, C), optional
        Each node's asymmetry in the first frame; without it no node is ``asymmetric``.

    Returns
    -------
    weak, asymmetric : ndarray of shape (K,), bool
        Found nodes too faint, and found nodes (not weak) whose shape changed.
    """
    found = np.isfinite(match.positions).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = match.strength / np.asarray(reference_strength).reshape(-1)
    usable = found & np.isfinite(ratio)
    typical = np.median(ratio[usable]) if usable.any() else 1.0
    weak = found & ~(ratio >= MIN_RELATIVE_STRENGTH * typical)
    asymmetric = np.zeros_like(found)
    if reference_asymmetry is not None:
        growth = match.asymmetry - np.asarray(reference_asymmetry).reshape(-1)
        asymmetric = found & ~weak & (growth > MAX_ASYMMETRY_GROWTH)
    return weak, asymmetric
