"""Whole-grid registration: where the grid went when it jumped further than half a pitch.

Per-node nearest matching (:mod:`._search`) assumes every dot is within half a pitch of
its prediction. When the camera is bumped or frames are skipped the whole sample moves
by several pitches, and nearest matching would then shift every node onto a
neighbouring dot: a result that looks perfect and is wrong by a whole pitch. Here the
predicted pattern of nodes is registered as a whole onto the new local maxima:

1. every offset from a predicted node to a maximum within the search range votes in a
   histogram of shifts; the peaks seed candidate motions;
2. each seed grows into an affine motion: fitted to the nodes it brings within a
   quarter pitch of a maximum, re-matched, refitted. A jump that came with strain (a
   stretch of a tensile test skipped) matches only a band of the grid at first, and
   the fit to that band extrapolates the strain to the rest;
3. the candidates are scored by the nodes they match. The grid's finite extent and its
   missing dots make the true motion score highest when the printed grid ends inside
   the search window;
4. a printed grid is periodic, so where it extends beyond the tracked nodes, motions
   that differ by a whole number of pitches score the same. They are told apart by the
   paper itself: :func:`texture_similarity` compares the paper between the dots (its
   texture, fibres, the sample's edges) of the previous frame with the new frame moved
   by each candidate. Dots are left out of the comparison because they match equally
   well at every lattice shift.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import map_coordinates, maximum_filter
from scipy.spatial import cKDTree

__all__ = [
    "Registration",
    "apply_affine",
    "compose_affine",
    "fit_affine",
    "register_pattern",
    "texture_points",
    "texture_similarity",
]

# Candidate shifts whose score (nodes matched) is within this fraction of the best are
# "tied": the periodic grid cannot tell them apart and the texture must decide.
TIE_FRACTION = 0.97
# Candidate motions grown from the histogram's peaks: enough for every lattice shift
# within about 4.5 pitches when the grid is periodic beyond the tracked nodes.
MAX_SEEDS = 64
# The texture decides only when its best candidate beats the others by this much in
# normalised cross-correlation; otherwise the paper carries too little texture.
TEXTURE_MARGIN = 0.1


@dataclass(frozen=True)
class Registration:
    """The motion that best maps the predicted nodes onto the new maxima.

    Attributes
    ----------
    affine : ndarray of shape (2, 3)
        Affine map from predicted to new (row, col), px: ``new = A[:, :2] @ p + A[:, 2]``.
    shift : ndarray of shape (2,)
        The mean (row, col) displacement it gives the nodes, px.
    matched : int
        Nodes within a quarter pitch of a maximum under ``affine``.
    ambiguous : bool
        Several motions differing by whole pitches matched as well, and the paper's
        texture could not tell them apart: the one nearest the prediction was kept.
    """

    affine: np.ndarray
    shift: np.ndarray
    matched: int
    ambiguous: bool


def apply_affine(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``affine`` (2, 3) applied to (K, 2) points.

    Parameters
    ----------
    affine : ndarray of shape (2, 3)
        ``[A | t]``: a point ``p`` (row, col) goes to ``A @ p + t``.
    points : ndarray of shape (K, 2)
        Points (row, col) px.

    Returns
    -------
    ndarray of shape (K, 2)
        The mapped points.
    """
    return np.asarray(points, float) @ affine[:, :2].T + affine[:, 2]


def compose_affine(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """The affine map ``outer(inner(p))``, (2, 3).

    Parameters
    ----------
    outer, inner : ndarray of shape (2, 3)
        Affine maps ``[A | t]``; ``inner`` is applied first.

    Returns
    -------
    ndarray of shape (2, 3)
        The composed map.
    """
    return np.column_stack([outer[:, :2] @ inner[:, :2], outer[:, :2] @ inner[:, 2] + outer[:, 2]])


def _translation(shift: ArrayLike) -> np.ndarray:
    return np.column_stack([np.eye(2), np.asarray(shift, float)])


def fit_affine(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares affine map ``dst ~ A @ [row, col, 1]``, as a (2, 3) matrix.

    Falls back to a translation when fewer than 3 points or collinear points are given.

    Parameters
    ----------
    src, dst : ndarray of shape (K, 2)
        Corresponding points (row, col) px.

    Returns
    -------
    ndarray of shape (2, 3)
        ``[A | t]`` mapping ``src`` onto ``dst``; ``[I | mean shift]`` in the fallback (a
        zero shift without points).
    """
    src = np.asarray(src, float).reshape(-1, 2)
    dst = np.asarray(dst, float).reshape(-1, 2)
    design = np.column_stack([src, np.ones(len(src))])
    if len(src) >= 3 and np.linalg.matrix_rank(design) == 3:
        coef, *_ = np.linalg.lstsq(design, dst, rcond=None)
        return coef.T
    shift = (dst - src).mean(axis=0) if len(src) else np.zeros(2)
    return np.column_stack([np.eye(2), shift])


def _grow(
    tree: cKDTree,
    maxima: np.ndarray,
    nodes: np.ndarray,
    affine: np.ndarray,
    radius: float,
    rounds: int = 8,
) -> tuple[np.ndarray, int]:
    """Refine a seed motion: fit an affine map to the nodes it matches, re-match, repeat.

    A seed shift usually fits only a band of the grid when the jump came with strain (a
    skipped stretch of a tensile test); the affine fit to that band extrapolates the
    strain, so the matched set grows to the whole grid in a few rounds.
    """
    best = -1
    for _ in range(rounds):
        dist, idx = tree.query(apply_affine(affine, nodes), distance_upper_bound=radius)
        hit = np.isfinite(dist)
        if hit.sum() <= best or hit.sum() < 3:
            break
        best = int(hit.sum())
        affine = fit_affine(nodes[hit], maxima[idx[hit]])
    dist, _ = tree.query(apply_affine(affine, nodes), distance_upper_bound=radius)
    return affine, int(np.isfinite(dist).sum())


def register_pattern(
    nodes: np.ndarray,
    maxima: np.ndarray,
    pitch_px: float,
    max_shift_px: float,
    texture: Callable[[np.ndarray], float] | None = None,
) -> Registration:
    """Register the predicted node pattern onto the maxima of a new frame.

    Parameters
    ----------
    nodes : ndarray of shape (K, 2)
        Predicted (row, col) of the tracked nodes.
    maxima : ndarray of shape (L, 2)
        Local maxima of the dot-filtered new frame, over a window covering the nodes
        and the search range.
    pitch_px : float
        Grid pitch, px.
    max_shift_px : float
        Largest shift searched.
    texture : callable, optional
        ``texture(affine) -> similarity`` of the paper between the dots for a candidate
        motion (:func:`texture_similarity`); breaks ties between motions that differ by
        whole pitches.

    Returns
    -------
    Registration
    """
    nodes = np.asarray(nodes, float).reshape(-1, 2)
    maxima = np.asarray(maxima, float).reshape(-1, 2)
    none = Registration(_translation((0.0, 0.0)), np.zeros(2), 0, False)
    if len(nodes) == 0 or len(maxima) == 0:
        return none
    tree = cKDTree(maxima)
    seeds = _vote_shifts(tree, maxima, nodes, pitch_px, max_shift_px)
    if len(seeds) == 0:
        return none
    radius = 0.25 * pitch_px
    grown = [_grow(tree, maxima, nodes, _translation(seed), radius) for seed in seeds]
    affines = [affine for affine, _ in grown]
    scores = np.array([score for _, score in grown])
    moved = [apply_affine(a, nodes) for a in affines]
    shifts = np.array([(m - nodes).mean(axis=0) for m in moved])
    tied = np.flatnonzero(scores >= TIE_FRACTION * scores.max())
    # Merge duplicates (several seeds grow into the same motion).
    keep: list[int] = []
    for i in tied[np.argsort(np.hypot(*shifts[tied].T))]:
        if all(np.abs(moved[i] - moved[j]).max() > radius for j in keep):
            keep.append(int(i))
    best, ambiguous = _choose(keep, scores, affines, texture)
    return Registration(affines[best], shifts[best], int(scores[best]), ambiguous)


def _vote_shifts(
    tree: cKDTree, maxima: np.ndarray, nodes: np.ndarray, pitch_px: float, max_shift_px: float
) -> np.ndarray:
    """Candidate shifts (S, 2) of the grid, most voted first: the seeds of the motions.

    Every node votes for the offsets to all maxima within ``max_shift_px``.
    """
    # A few hundred evenly spread nodes are plenty of voters.
    voters = nodes[:: max(1, len(nodes) // 300)]
    near = tree.query_ball_point(voters, max_shift_px)
    offsets = np.concatenate(
        [maxima[j] - v for v, j in zip(voters, near, strict=True) if len(j)] or [np.zeros((0, 2))]
    )
    if len(offsets) == 0:
        return offsets
    # Vote in cells of a quarter pitch; a peak may straddle cells, so the votes are
    # pooled over 2 x 2 cells and every local maximum with a fifth of the best votes
    # seeds a candidate (a jump with strain spreads its votes over several cells).
    cell = 0.25 * pitch_px
    keys = np.floor(offsets / cell).astype(np.int64)
    origin = keys.min(axis=0)
    keys -= origin
    hist = np.zeros(keys.max(axis=0) + 2)
    np.add.at(hist, (keys[:, 0], keys[:, 1]), 1.0)
    pooled = hist.copy()
    pooled[1:] += hist[:-1]
    pooled[:, 1:] += pooled[:, :-1].copy()
    peaks = np.argwhere(
        (pooled == maximum_filter(pooled, size=3)) & (pooled >= 0.2 * pooled.max())
    )
    # Most votes first; among equal votes (a periodic grid) the smallest shifts first.
    # The seed is the corner shared by the pooled cells.
    seeds = (peaks + origin) * cell
    order = np.lexsort((np.hypot(*seeds.T), -pooled[tuple(peaks.T)]))
    return seeds[order[:MAX_SEEDS]]


def _choose(
    keep: list[int],
    scores: np.ndarray,
    affines: list[np.ndarray],
    texture: Callable[[np.ndarray], float] | None,
) -> tuple[int, bool]:
    """Which of the distinct motions ``keep`` (smallest shift first) wins, and if in doubt.

    Several motions fit the dots: a strictly better dot score wins first (the grid's
    edge or a missing dot), then the paper's texture, then the smallest shift (flagged
    ambiguous).
    """
    if len(keep) == 1:
        return keep[0], False
    top_score = max(scores[i] for i in keep)
    strict = [i for i in keep if scores[i] == top_score]
    if len(strict) == 1 and top_score > min(scores[i] for i in keep):
        return strict[0], False
    if texture is not None:
        # NaN (the candidate moves the paper out of view) ranks last.
        sim = np.array([texture(affines[i]) for i in keep])
        sim = np.where(np.isfinite(sim), sim, -np.inf)
        order = np.argsort(sim)[::-1]
        if np.isfinite(sim[order[0]]) and sim[order[0]] - sim[order[1]] > TEXTURE_MARGIN:
            return keep[order[0]], False
    return keep[0], True


def texture_points(
    shape: tuple[int, int],
    nodes: np.ndarray,
    dots: np.ndarray,
    dot_radius_px: float,
    pitch_px: float,
    max_points: int = 8000,
) -> np.ndarray:
    """Pixels of the paper between the dots around the tracked nodes, shape (P, 2).

    A regular lattice of integer pixels over the nodes' bounding box (grown by a pitch),
    thinned to at most ``max_points``, without those closer than the dot radius plus
    2 px to any dot in ``dots``.

    Parameters
    ----------
    shape : (int, int)
        Shape of the frame.
    nodes : ndarray of shape (K, 2)
        Tracked node positions (row, col) px.
    dots : ndarray of shape (D, 2)
        Dot centres to keep away from.
    dot_radius_px : float
        Dot radius in px.
    pitch_px : float
        Grid pitch in px.
    max_points : int, optional
        Most points kept.

    Returns
    -------
    ndarray of shape (P, 2), int
        The pixels (row, col); empty without nodes.
    """
    nodes = np.asarray(nodes, float).reshape(-1, 2)
    if len(nodes) == 0:
        return np.zeros((0, 2), int)
    lo = np.maximum(np.floor(nodes.min(axis=0) - pitch_px).astype(int), 0)
    hi = np.minimum(np.ceil(nodes.max(axis=0) + pitch_px).astype(int), np.array(shape) - 1)
    area = max(float(np.prod(hi - lo)), 1.0)
    step = max(1, int(np.ceil(np.sqrt(area / max_points))))
    rr, cc = np.mgrid[lo[0] : hi[0] : step, lo[1] : hi[1] : step]
    pts = np.stack([rr.ravel(), cc.ravel()], axis=1)
    if len(dots) and len(pts):
        dist, _ = cKDTree(np.asarray(dots, float)).query(pts)
        pts = pts[dist > dot_radius_px + 2.0]
    return pts


def texture_similarity(
    values: np.ndarray,
    image: np.ndarray,
    points: np.ndarray,
    affine: np.ndarray,
) -> float:
    """Normalised cross-correlation of the paper between two frames under a motion.

    Parameters
    ----------
    values : ndarray of shape (P,)
        The previous frame at ``points`` (all tracking keeps of it).
    image : ndarray of shape (M, N)
        The new frame.
    points : ndarray of shape (P, 2)
        Integer pixels of the previous frame between the dots (:func:`texture_points`).
    affine : ndarray of shape (2, 3)
        The candidate motion from the previous frame to ``image``, (row, col) px.

    Returns
    -------
    float
        In [-1, 1]; NaN when fewer than 50 points land inside the new frame.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return float("nan")
    moved = apply_affine(affine, pts)
    b = map_coordinates(np.asarray(image, float), moved.T, order=1, mode="constant", cval=np.nan)
    ok = np.isfinite(b)
    if ok.sum() < 50:
        return float("nan")
    a = np.asarray(values, float)[ok]
    a = a - a.mean()
    b = b[ok] - b[ok].mean()
    den = np.sqrt(np.sum(a * a) * np.sum(b * b))
    return float(np.sum(a * b) / den) if den > 0 else float("nan")
