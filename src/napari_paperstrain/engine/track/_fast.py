"""The :class:`~.track.Tracker`'s fast path, and its per-frame checks at full-size cost.

A real test loses markers: a dot hidden in the first frame is never tracked, and a dot
covered for good (a fibre, a fold) stays lost. Requiring every node to be confirmed
would then send every later frame to the full search, ~8 times slower at 26 MP.
:func:`fast_match` instead

* refines from their predictions only the nodes seen in the previous frame
  (:func:`~.track.refine_confirmed`); if more than a few of them are not
  confirmed (:func:`few_newly_lost`), something happened to the grid (a jump, a wide
  occlusion) and the caller runs the full search (:func:`~.track.match_frame`) with its
  re-registration, while a few newly lost nodes join the lost ones below;
* searches for each lost-but-tracked node, predicted from its neighbours, with the full
  search's own steps (eq. 3 filter, local maxima, nearest unique maximum within half a
  pitch, sub-pixel refinement, the motion-consistency gate) restricted to a window
  around its prediction. A node still hidden there is simply not found: few matches in
  those windows say nothing about the grid, so they never trigger a re-registration.

The Tracker's texture check, :func:`~.track.texture_similarity`, interpolates the
frame it is given with ``map_coordinates``, which converts the whole frame to float64
(208 MB and ~0.1 s at 26 MP, every frame). :func:`local_texture_similarity` reads only
the pixels it interpolates and returns the same value (to rounding).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from napari_paperstrain.engine._params import DotGeometry
from napari_paperstrain.engine.detect import dot_kernel, refine_subpixel
from napari_paperstrain.engine.grid import nearest_unique, quadratic_design
from napari_paperstrain.engine.track._confirm import refine_confirmed
from napari_paperstrain.engine.track._registration import apply_affine, texture_similarity
from napari_paperstrain.engine.track._search import FrameMatch, consistent_moves, maxima_near
from napari_paperstrain.engine.track._trust import dot_asymmetry

__all__ = [
    "fast_match",
    "few_newly_lost",
    "fill_smooth",
    "local_texture_similarity",
]

# The windows around lost nodes are searched only while their area stays below this
# fraction of the full search's: beyond it, the full search is as cheap and also checks
# the grid as a whole (many nodes lost at once).
MAX_WINDOW_FRACTION = 0.25
# At most this fraction of the seen nodes may fail their prediction in one frame and be
# searched in windows (:func:`few_newly_lost`); more sends the frame to the full search.
MAX_NEWLY_LOST_FRACTION = 0.05
_IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def few_newly_lost(n_failed: int, n_seen: int, grid_shape: tuple[int, int]) -> bool:
    """Whether ``n_failed`` of ``n_seen`` nodes failing their prediction is a local loss.

    A jump of the grid fails many nodes at once, at the least a whole edge row or
    column (the predictions beyond the grid find no dot); a few failures, less than
    half the shorter side of the grid and at most :data:`MAX_NEWLY_LOST_FRACTION` of
    the seen nodes, can only be dots covered or damaged where they are.

    Parameters
    ----------
    n_failed : int
        Nodes seen in the previous frame that the fast path did not find.
    n_seen : int
        Nodes seen in the previous frame.
    grid_shape : (int, int)
        Rows and columns of the grid.

    Returns
    -------
    bool
        True for a local loss (the lost nodes are searched in windows), False for none or
        for a loss that calls for the full search.
    """
    limit = min(MAX_NEWLY_LOST_FRACTION * n_seen, 0.5 * min(grid_shape))
    # One node alone never fails in a jump of a grid at least two nodes on a side.
    return 0 < n_failed < limit or (n_failed == 1 and min(grid_shape) >= 2)


def fill_smooth(values: np.ndarray, have: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Fill ``values`` (K, 2) where not ``have`` by a quadratic fit over grid indices.

    Parameters
    ----------
    values : ndarray of shape (K, 2)
        One value per node, nodes in row-major order of ``shape``.
    have : ndarray of shape (K,), bool
        Where ``values`` holds a value.
    shape : (int, int)
        Rows and columns of the grid.

    Returns
    -------
    ndarray of shape (K, 2)
        ``values`` where ``have``, the fit elsewhere (the mean of the known values when
        fewer than 12 are known); a copy.
    """
    out = values.copy()
    if have.all() or not have.any():
        return out
    rr, cc = np.divmod(np.arange(len(values)), shape[1])
    design = quadratic_design(rr / max(shape[0] - 1, 1), cc / max(shape[1] - 1, 1))
    if have.sum() >= 2 * design.shape[1]:
        coef, *_ = np.linalg.lstsq(design[have], values[have], rcond=None)
        out[~have] = design[~have] @ coef
    else:
        out[~have] = values[have].mean(axis=0)
    return out


def local_texture_similarity(
    values: np.ndarray, image: np.ndarray, points: np.ndarray, affine: np.ndarray
) -> float:
    """:func:`~.track.texture_similarity` reading only the pixels it interpolates.

    Each moved point's 2 x 2 neighbourhood is stacked into a (2P, 2) image; points that
    land outside the frame (or exactly off its last row or column) get NaN, as the
    ``constant`` border mode of the whole-frame version gives them.

    Parameters
    ----------
    values : ndarray of shape (P,)
        The previous frame at ``points``.
    image : ndarray of shape (M, N)
        The new frame.
    points : ndarray of shape (P, 2)
        Integer pixels of the previous frame between the dots (:func:`texture_points`).
    affine : ndarray of shape (2, 3)
        The candidate motion from the previous frame to ``image``, (row, col) px.

    Returns
    -------
    float
        As :func:`texture_similarity` gives it: in [-1, 1], NaN when too few points land
        inside the frame.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return float("nan")
    moved = apply_affine(affine, pts)
    shape = np.array(image.shape[:2])
    inside = ((moved >= 0) & (moved <= shape - 1)).all(axis=1)
    base = np.floor(np.where(inside[:, None], moved, 0.0)).astype(int)
    base = np.clip(base, 0, np.maximum(shape - 2, 0))
    pair = np.arange(2)
    rows = np.minimum(base[:, :1] + pair, shape[0] - 1)
    cols = np.minimum(base[:, 1:] + pair, shape[1] - 1)
    patches = np.asarray(image)[rows[:, :, None], cols[:, None, :]].astype(float)
    patches[~inside] = np.nan
    local = np.where(inside[:, None], moved - base, 0.0)
    local[:, 0] += 2 * np.arange(len(pts))
    return texture_similarity(values, patches.reshape(-1, 2), local, _IDENTITY)


def _search_windows(
    image: np.ndarray,
    pred: np.ndarray,
    lost: np.ndarray,
    known: np.ndarray,
    res_px_per_mm: float,
    dot_mm: float,
    pitch_mm: float,
    threshold: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The full search's matching for each ``lost`` node, in a window around it.

    Returns the lost nodes that took a maximum, their refined positions, refinement
    flags and strengths, and the maxima of all the windows.
    """
    pitch_px = res_px_per_mm * pitch_mm
    kernel = dot_kernel(res_px_per_mm, dot_mm)
    pad = kernel.shape[0] + int(pitch_px)  # match_frame's margin around the nodes
    half = 0.5 * pitch_px
    known_idx = np.flatnonzero(known)
    tree = cKDTree(pred[known])
    nodes, starts, all_maxima = [], [], []
    for j in np.flatnonzero(lost):
        maxima, _ = maxima_near(image, pred[j : j + 1], pad, kernel, threshold, pitch_px)
        all_maxima.append(maxima)
        # The nodes that could claim these maxima compete for them as in the full search,
        # so a lost node never takes a neighbour's dot.
        near = known_idx[tree.query_ball_point(pred[j], pad)]
        owner = nearest_unique(pred[near], maxima.astype(float), half)[near == j]
        if len(owner) and owner[0] >= 0:
            nodes.append(j)
            starts.append(maxima[owner[0]])
    maxima = np.concatenate(all_maxima) if all_maxima else np.zeros((0, 2), int)
    if not nodes:
        return np.zeros(0, int), np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0), maxima
    radius = 0.5 * dot_mm * res_px_per_mm
    pos, ok, strength = refine_subpixel(image, np.array(starts), radius, pitch_px)
    return np.array(nodes), pos, ok, strength, maxima


def fast_match(
    image: np.ndarray,
    pred: np.ndarray,
    seen: np.ndarray,
    reference_strength: np.ndarray,
    *,
    dots: DotGeometry,
    grid_shape: tuple[int, int],
) -> tuple[FrameMatch, str] | None:
    """The grid matched from its predictions, or None when the full search must decide.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The new frame, grey in [0, 1].
    pred : ndarray of shape (K, 2)
        Predicted (row, col) of each node (NaN: not tracked).
    seen : ndarray of shape (K,), bool
        Nodes valid in the previous frame (refined from their predictions); the other
        nodes with a finite prediction are searched in windows.
    reference_strength : ndarray of shape (K,)
        Each node's first-frame dot strength.
    dots : DotGeometry
        RES, pitch and dot size, and the sequence's threshold on the dot-filtered image
        (not finite: None is returned, the full search picks a threshold).
    grid_shape : (R, C)
        The grid's shape (``pred`` is its nodes, row by row).

    Returns
    -------
    (FrameMatch, path) or None
        ``path`` is ``"fast"`` (every tracked node seen and confirmed) or ``"windows"``
        (the seen ones confirmed, the lost ones searched in windows). None when more
        seen nodes are not confirmed than :func:`few_newly_lost` allows, or the windows
        would cost as much as the full search.
    """
    known = np.isfinite(pred).all(axis=1)
    seen = seen & known
    res_px_per_mm, dot_mm, pitch_mm = dots.res_px_per_mm, dots.dot_mm, dots.pitch_mm
    threshold = dots.threshold
    if not seen.any() or not np.isfinite(threshold):
        return None
    pitch_px = res_px_per_mm * pitch_mm
    pad = dot_kernel(res_px_per_mm, dot_mm).shape[0] + int(pitch_px)
    span = np.ptp(pred[known], axis=0) + 2 * pad
    # More lost nodes than this and their windows cost as much as the full search.
    most = int(MAX_WINDOW_FRACTION * np.prod(span)) // (2 * pad + 1) ** 2
    if (known & ~seen).sum() > most:  # the nodes lost before are too many already
        return None
    k = len(pred)
    ref = np.asarray(reference_strength, float).reshape(-1)
    pos, ok, st = refine_confirmed(image, pred[seen], ref[seen], dots=dots)
    if not ok.all():
        if not few_newly_lost(int((~ok).sum()), int(seen.sum()), grid_shape):
            return None
        # A few dots covered in this frame (dust, a fibre, a finger) while all the others
        # moved as predicted: the grid did not jump, so these are searched in windows
        # like the nodes lost before.
        seen = seen.copy()
        seen[np.flatnonzero(seen)[~ok]] = False
        pos, st, ok = pos[ok], st[ok], ok[ok]
    lost = known & ~seen
    if lost.sum() > most:
        return None
    out = np.full((k, 2), np.nan)
    strength = np.zeros(k)
    out[seen], strength[seen] = pos, st
    window_maxima = np.zeros((0, 2), int)
    if lost.any():
        nodes, wpos, wok, wst, window_maxima = _search_windows(
            image, pred, lost, known, res_px_per_mm, dot_mm, pitch_mm, threshold
        )
        if len(nodes):
            # The full search's gate, against the motion of the whole frame.
            moves = np.concatenate([pos - pred[seen], wpos - pred[nodes]])
            keep = consistent_moves(moves, np.concatenate([ok, wok]), pitch_px)[len(pos) :]
            out[nodes[keep]] = wpos[keep]
            strength[nodes] = wst
    radius = 0.5 * dot_mm * res_px_per_mm
    asym = dot_asymmetry(image, out, radius, strength)
    found = np.isfinite(out).all(axis=1)
    # The texture of the next frame leaves out every dot: found, in a window, or where
    # the grid puts a node not found (a dot hidden from the first frame may show).
    maxima = np.concatenate(
        [out[found], window_maxima, fill_smooth(np.nan_to_num(out), found, grid_shape)[~found]]
    )
    return FrameMatch(out, strength, asym, None, maxima, threshold), (
        "windows" if lost.any() else "fast"
    )
