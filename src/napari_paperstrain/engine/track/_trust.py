"""Whether a tracked marker, or the whole grid, is still to be trusted.

Three checks used by :mod:`._search`, each a function:

* :func:`dot_asymmetry`: the sub-pixel estimator of :mod:`.detect` finds the centre of a
  centrally symmetric dot, so a dot whose shape stopped being symmetric (a fibre or a
  speck of dust across it) gives a biased centre even when it is as dark as ever. The
  asymmetry is the RMS difference between the image and its 180-degree rotation about
  the centre, relative to the dot's depth; the tracker compares it with the same dot's
  value in the first frame, so a fibre printed over from the start (which moves with
  the dot and biases every frame alike) is not flagged there.
  :func:`suspect_dots` names those instead: the first frame's dots far more asymmetric
  than the rest of the grid, for the user to look at and delete.
* :func:`link_excess`: how much each link between neighbouring nodes changed from the
  previous frame beyond the grid's typical change, px. Paper strains by fractions of a
  percent per frame, so a link that opens or closes by a quarter pitch is a tear, or a
  node matched to the wrong dot.
* :func:`find_break`: the sample broke when torn links (compared with the first
  frame), or markers that vanished between still-visible ones, form a line across at
  least half the grid.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = [
    "dot_asymmetry",
    "find_break",
    "first_break",
    "link_excess",
    "outlier_nodes",
    "suspect_dots",
    "suspect_unplaced",
]

#: A first-frame dot this many times as asymmetric as the grid's median is suspect ...
SUSPECT_FACTOR = 3.0
#: ... and at least this asymmetric (the growth that makes a later frame's dot
#: distrusted, ``track_search.MAX_ASYMMETRY_GROWTH``): a clean grid has no suspects.
SUSPECT_MIN_ASYMMETRY = 0.05

#: A link whose change exceeds the grid's typical change by this fraction of a pitch is torn.
TORN_FRACTION = 0.25


def dot_asymmetry(
    image: np.ndarray, centres: np.ndarray, radius_px: float, depth: np.ndarray
) -> np.ndarray:
    """RMS of ``I(c + d) - I(c - d)`` over the dot and its edge, divided by its depth.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey frame in [0, 1] (any real dtype).
    centres : ndarray of shape (K, 2)
        Refined (row, col) dot centres; NaN rows give NaN.
    radius_px : float
        Dot radius, px; the comparison reaches 2 px beyond it (the blurred edge).
    depth : ndarray of shape (K,)
        The dots' strength (contrast) from :func:`~.detect.refine_subpixel`.

    Returns
    -------
    ndarray of shape (K,)
        0 for a perfectly symmetric dot; about 0.1 for a thin fibre across it.

    Notes
    -----
    The samples ``c + d`` and ``c - d`` for integer offsets ``d`` all share the centre's
    fractional part, so their bilinear interpolation is one 2 x 2 weighting of the
    window, read at integer offsets; ``c - d`` is then the window turned by 180 degrees.
    Summing the squared differences over the whole disc counts each pair (d, -d) twice,
    and the centre not at all, so the mean over half the disc is the sum over
    ``2 * n_half``. Only these windows are read (interpolated in float32, summed in
    float64): a 26 MP frame is never converted as a whole. Beyond the frame's border
    the nearest pixel is used.
    """
    c = np.asarray(centres, float).reshape(-1, 2)
    depth = np.asarray(depth, float).reshape(-1)
    out = np.full(len(c), np.nan)
    ok = np.isfinite(c).all(axis=1) & (depth > 0)
    if not ok.any():
        return out
    # The samples reach 2 px past the dot: its blurred edge.
    reach = radius_px + 2.0
    k = int(np.ceil(reach))
    dy, dx = np.mgrid[-k : k + 1, -k : k + 1]
    disc = (dy * dy + dx * dx <= reach * reach).ravel().astype(float)
    n_half = (disc.sum() - 1) / 2
    cc = c[ok]
    base = np.floor(cc).astype(int)
    frac = (cc - base).astype(np.float32)
    size = 2 * k + 2
    corner = base - k
    img = np.asarray(image)
    win = np.empty((len(cc), size, size), np.float32)
    # Slices for the dots inside the frame (cheaper than fancy indexing) ...
    inner = ((corner >= 0) & (corner + size <= np.array(img.shape[:2]))).all(axis=1)
    for i in np.flatnonzero(inner):
        r, q = corner[i]
        win[i] = img[r : r + size, q : q + size]
    if not inner.all():
        # ... and indices clipped to the frame (the nearest pixel) for the others.
        steps = np.arange(size)
        rows = np.clip(corner[~inner, :1] + steps, 0, img.shape[0] - 1)
        cols = np.clip(corner[~inner, 1:] + steps, 0, img.shape[1] - 1)
        win[~inner] = img[rows[:, :, None], cols[:, None, :]]
    fy, fx = frac[:, 0, None, None], frac[:, 1, None, None]
    top = win[:, :-1, :-1] + fx * (win[:, :-1, 1:] - win[:, :-1, :-1])
    bottom = win[:, 1:, :-1] + fx * (win[:, 1:, 1:] - win[:, 1:, :-1])
    bottom -= top
    bottom *= fy
    top += bottom  # top[:, k + i, k + j]: the image at the centre + (i, j)
    diff = top - top[:, ::-1, ::-1]
    diff *= diff
    out[ok] = np.sqrt(diff.reshape(len(cc), -1) @ disc / (2 * n_half)) / depth[ok]
    return out


def suspect_dots(asymmetry: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The first frame's dots that a fibre (or a speck) probably crosses.

    A fibre printed over a dot from the first frame moves with it, so tracking never
    sees its asymmetry grow; yet it pulls the dot's centre by up to a pixel and a half,
    and by a different amount as the paper stretches (an accuracy audit: 23 of 252 dots
    under 60 fibres were off by more than 0.1 px, local strains by up to 4000
    microstrain, none flagged). Such a dot is far more asymmetric than the rest.

    Parameters
    ----------
    asymmetry : ndarray of shape (R, C)
        :func:`dot_asymmetry` of each first-frame dot (NaN where none).
    valid : ndarray of shape (R, C), bool
        The nodes that have a dot.

    Returns
    -------
    ndarray of shape (R, C), bool
        Valid dots more asymmetric than both :data:`SUSPECT_FACTOR` times the median of
        the valid dots and :data:`SUSPECT_MIN_ASYMMETRY`. Measured on 60 fibres at
        24 px/mm: 21 to 23 of the 26 to 28 dots off by more than 0.01 px at 5 % strain
        are named, with 0 to 3 others; none on the same paper without fibres.
    """
    asym = np.asarray(asymmetry, float)
    ok = np.asarray(valid, bool) & np.isfinite(asym)
    if not ok.any():
        return np.zeros(asym.shape, bool)
    limit = max(SUSPECT_FACTOR * float(np.median(asym[ok])), SUSPECT_MIN_ASYMMETRY)
    return ok & (np.where(ok, asym, 0.0) > limit)


def suspect_unplaced(
    asymmetry: np.ndarray | None,
    valid: np.ndarray,
    placed: Iterable[tuple[int, int]] = (),
) -> np.ndarray:
    """:func:`suspect_dots` less the nodes the user placed by hand (they looked at those).

    Parameters
    ----------
    asymmetry : ndarray of shape (R, C) or None
        The first frame's ``FirstFrame.asymmetry``; None (a first frame set up without
        it) gives no suspect.
    valid : ndarray of shape (R, C), bool
        The nodes that have a dot.
    placed : iterable of (grid_row, grid_col)
        The forced nodes of the corrections.

    Returns
    -------
    ndarray of shape (R, C), bool
    """
    if asymmetry is None:
        return np.zeros(np.shape(valid), bool)
    suspect = suspect_dots(asymmetry, valid)
    for node in placed:
        suspect[tuple(node)] = False
    return suspect


def link_excess(
    previous: np.ndarray, current: np.ndarray, both: np.ndarray, axis: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Change of each link along ``axis`` beyond the grid's typical change, px.

    Parameters
    ----------
    previous, current : ndarray of shape (R, C, 2)
        Node positions in the previous and the current frame.
    both : ndarray of shape (R, C), bool
        Nodes valid in both frames; a link joins consecutive such nodes of a line.
    axis : int
        0 for the links within each column (along the rows), 1 within each row.

    Returns
    -------
    line, i0, i1 : ndarray of int, shape (L,)
        The column (axis 0) or row (axis 1) of each link, and its ends ``i0 < i1``.
    excess : ndarray of shape (L,)
        How much the link changed beyond ``(i1 - i0)`` times the median change per
        grid step (the uniform part of the strain), px.
    """
    prev = np.moveaxis(previous, axis, 0)
    cur = np.moveaxis(current, axis, 0)
    ok = np.moveaxis(both, axis, 0)
    n = ok.shape[0]
    # The last valid node before each node of its line (-1: none).
    index = np.where(ok, np.arange(n)[:, None], -1)
    before = np.vstack([np.full((1, ok.shape[1]), -1), np.maximum.accumulate(index, axis=0)[:-1]])
    i1, line = np.nonzero(ok & (before >= 0))
    i0 = before[i1, line]
    if len(i1) == 0:
        empty = np.zeros(0, int)
        return empty, empty, empty, np.zeros(0)
    change = (cur[i1, line] - cur[i0, line]) - (prev[i1, line] - prev[i0, line])
    steps = (i1 - i0)[:, None]
    typical = np.median(change / steps, axis=0)
    return line, i0, i1, np.hypot(*(change - steps * typical).T)


def outlier_nodes(
    previous: np.ndarray, current: np.ndarray, both: np.ndarray, pitch_px: float
) -> np.ndarray:
    """Nodes whose every direct link (at least two) to a neighbour is torn, (R, C) bool.

    Such a node disagrees with all its neighbours' motion: it took the wrong dot or a
    fibre, while the sheet around it is intact.

    Parameters
    ----------
    previous, current : ndarray of shape (R, C, 2)
        Node positions in the previous and the current frame.
    both : ndarray of shape (R, C), bool
        Nodes valid in both frames.
    pitch_px : float
        Grid pitch in px: a link is torn when it changed by more than
        :data:`TORN_FRACTION` of it beyond the grid's typical change (:func:`link_excess`).

    Returns
    -------
    ndarray of shape (R, C), bool
        The outlier nodes.
    """
    bad = np.zeros(both.shape, int)
    total = np.zeros(both.shape, int)
    limit = TORN_FRACTION * pitch_px
    for axis in (0, 1):
        line, i0, i1, excess = link_excess(previous, current, both, axis)
        direct = i1 - i0 == 1
        for end in (i0, i1):
            rc = (end[direct], line[direct]) if axis == 0 else (line[direct], end[direct])
            np.add.at(total, rc, 1)
            np.add.at(bad, rc, (excess[direct] > limit).astype(int))
    return (total >= 2) & (bad == total)


def _longest_crack(cuts: dict[int, set[float]], skip: int, reach: float) -> int:
    """Longest chain of cut lines: each cut within ``reach`` nodes of one in a previous
    line at most ``skip`` lines back."""
    best: dict[tuple[int, float], int] = {}
    for line in sorted(cuts):
        for pos in cuts[line]:
            run = 1
            for prev_line in range(line - skip, line):
                for prev_pos in cuts.get(prev_line, ()):
                    if abs(pos - prev_pos) <= reach:
                        run = max(run, best[(prev_line, prev_pos)] + 1)
            best[(line, pos)] = run
    return max(best.values(), default=0)


def find_break(
    reference: np.ndarray,
    reference_valid: np.ndarray,
    current: np.ndarray,
    is_valid: np.ndarray,
    was_valid: np.ndarray,
    pitch_px: float,
    min_fraction: float = 0.5,
) -> bool:
    """Whether the sample is broken in the current frame.

    Parameters
    ----------
    reference, current : ndarray of shape (R, C, 2)
        Node positions in the first and the current frame. Links are compared with the
        first frame, so that a crack opening slowly over many frames is seen too.
    reference_valid, is_valid : ndarray of shape (R, C), bool
        Validity of the markers in the first and the current frame.
    was_valid : ndarray of shape (R, C), bool
        Validity in the previous frame: markers lost since then may mark the crack.
    pitch_px : float
        Grid pitch in px of the first frame.
    min_fraction : float
        The crack must cross at least this fraction of the grid's lines.

    Returns
    -------
    bool
        True when, along either grid direction, torn links (:data:`TORN_FRACTION`) or
        markers lost between markers still valid on both sides form one chain of cuts
        across ``min_fraction`` of the lines. Scattered losses (dust, fibres) and
        markers leaving the view at the grid's edge are not a break.
    """
    both = reference_valid & is_valid
    limit = TORN_FRACTION * pitch_px
    # Markers lost between visible ones count only while most of the grid is still
    # seen: a dark or blurred frame loses markers everywhere without any crack.
    mostly_seen = is_valid.sum() >= 0.85 * was_valid.sum()
    for axis in (0, 1):
        torn: dict[int, set[float]] = {}
        line, i0, i1, excess = link_excess(reference, current, both, axis)
        for k in np.flatnonzero(excess > limit):
            torn.setdefault(int(line[k]), set()).add(0.5 * (i0[k] + i1[k]))
        gone: dict[int, set[float]] = {}
        lost = np.moveaxis(was_valid & ~is_valid & mostly_seen, axis, 0)
        still = np.moveaxis(is_valid, axis, 0)
        for i, line in np.argwhere(lost):
            column = still[:, line]
            if column[:i].any() and column[i + 1 :].any():
                gone.setdefault(int(line), set()).add(float(i))
        n_lines = int((np.moveaxis(is_valid | was_valid, axis, 0).sum(axis=0) >= 2).sum())
        need = max(3, min_fraction * n_lines)
        # Torn links may skip a line (a marker missing since the first frame); lost
        # markers must form an unbroken line, or scattered dust would look like a crack.
        if n_lines >= 3 and (
            _longest_crack(torn, skip=2, reach=1.5) >= need
            or _longest_crack(gone, skip=1, reach=1.0) >= need
        ):
            return True
    return False


def first_break(positions: np.ndarray, valid: np.ndarray, pitch_px: float) -> int | None:
    """The first frame of a tracked sequence at which the sample is broken.

    Either :func:`find_break` sees the crack in that frame, or tracking ended there: no
    marker is valid from that frame to the end (as :class:`~.track.Tracker` leaves
    the frames from the break on).

    Parameters
    ----------
    positions : ndarray of shape (F, R, C, 2)
        Tracked (row, col) px per frame and grid node.
    valid : ndarray of shape (F, R, C), bool
        Which markers are valid in each frame.
    pitch_px : float
        Grid pitch in px of the first frame.

    Returns
    -------
    int or None
        The break frame (1 or later); None when the sample is not broken in any frame.
    """
    seen = valid.reshape(len(valid), -1).any(axis=1)
    last_seen = int(np.flatnonzero(seen)[-1]) if seen.any() else 0
    for f in range(1, len(positions)):
        if f > last_seen:
            return f
        if find_break(positions[0], valid[0], positions[f], valid[f], valid[f - 1], pitch_px):
            return f
    return None
