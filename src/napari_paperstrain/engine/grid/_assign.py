"""The region of interest and the first-frame grid assignment (section 2.2, Fig. 2c, 2f).

The user gives four corner dots of the printed grid, roughly (within a quarter pitch).
They span a theoretical square grid; each node of it takes the nearest detected dot
closer than half a pitch, so that fibres, dust and dots outside the quadrilateral are
discarded. A node with no dot is reported missing, never invented.

The theoretical grid is first the bilinear patch between the corners. Lens distortion
and perspective bend the real grid away from it, so after a first assignment the nodes
are re-predicted from a smooth (quadratic) fit to the dots already assigned and the
assignment is repeated: this keeps every node within a small fraction of a pitch of its
dot even on grids of 30 x 50 dots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from skimage.measure import points_in_poly

# The user's corrections are their own module; grid.Corrections stays their public name.
from napari_paperstrain.engine._errors import CornerError
from napari_paperstrain.engine.grid._corrections import Corrections, apply_corrections

__all__ = [
    "Corrections",
    "GridAssignment",
    "apply_corrections",
    "assign_grid",
    "dot_taken",
    "grid_nodes",
    "grid_shape",
    "order_corners",
    "snap_corners",
]


def order_corners(corners: np.ndarray) -> np.ndarray:
    """Order four corner points as top-left, top-right, bottom-right, bottom-left.

    Parameters
    ----------
    corners : array-like of shape (4, 2)
        (row, col) of the four corner dots, in any order.

    Returns
    -------
    ndarray of shape (4, 2)

    Raises
    ------
    ValueError
        If the points do not form a convex quadrilateral of some size.
    """
    pts = np.asarray(corners, dtype=float)
    if pts.shape != (4, 2):
        raise ValueError(
            f"the ROI needs exactly 4 corner points (row, col); got an array of shape {pts.shape}"
        )
    if not np.isfinite(pts).all():
        y, x = pts[np.flatnonzero(~np.isfinite(pts).all(axis=1))[0]]
        raise ValueError(
            f"the ROI corners must be finite numbers, not (row {y:g}, col {x:g}); give the "
            "pixel row, col of the four corner dots"
        )
    centre = pts.mean(axis=0)
    # With rows pointing down, increasing atan2(row, col) runs clockwise on screen.
    angle = np.arctan2(pts[:, 0] - centre[0], pts[:, 1] - centre[1])
    pts = pts[np.argsort(angle)]
    first = int(np.argmin(pts.sum(axis=1)))
    pts = np.roll(pts, -first, axis=0)
    edges = np.roll(pts, -1, axis=0) - pts
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1]
    cross -= edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    area = 0.5 * abs(
        np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - pts[:, 1] * np.roll(pts[:, 0], -1))
    )
    span = np.max(np.linalg.norm(pts[:, None] - pts[None], axis=-1))
    if area < 0.02 * span**2 or not (np.all(cross > 0) or np.all(cross < 0)):
        raise ValueError(
            "the 4 ROI corners do not form a convex quadrilateral (collinear, repeated or "
            "crossed points); click the four corner dots of the grid"
        )
    return pts


def _edge_gaps(a: np.ndarray, b: np.ndarray, positions: np.ndarray, pitch_px: float) -> int:
    """Number of grid gaps between dots ``a`` and ``b``, counted on the dots along the edge.

    A projective view keeps the edge straight, so its dots lie on the segment; their
    spacing shrinks with perspective, so each gap is measured against its neighbours'
    median, which also counts a missing dot as two gaps.
    """
    edge = b - a
    length = np.linalg.norm(edge)
    if len(positions) == 0 or length == 0:
        return int(round(length / pitch_px))
    u = edge / length
    rel = positions - a
    along = rel @ u
    across = np.abs(rel @ np.array([-u[1], u[0]]))
    keep = (
        (across < 0.3 * pitch_px) & (along > -0.3 * pitch_px) & (along < length + 0.3 * pitch_px)
    )
    t = np.sort(along[keep])
    if len(t) < 2:
        return int(round(length / pitch_px))
    # The typical spacing, from gaps with near-duplicates (a fibre beside a dot) dropped.
    kept = [t[0]]
    for v in t[1:]:
        if v - kept[-1] > 0.4 * pitch_px:
            kept.append(v)
    if len(kept) < 2:
        return int(round(length / pitch_px))
    typical = float(np.median(np.diff(kept)))
    # Walk from corner a to corner b, taking the next maximum at least 0.6 of the spacing
    # on: a fibre between two dots is stepped over instead of splitting a gap in two,
    # while perspective (spacing changing by tens of per cent along an edge) is not.
    walk = [0.0]
    for v in t[(t > 0.3 * typical) & (t < length - 0.3 * typical)]:
        if v - walk[-1] >= 0.6 * typical:
            walk.append(float(v))
    if length - walk[-1] < 0.6 * typical and len(walk) > 1:
        walk[-1] = length
    else:
        walk.append(length)
    gaps = np.diff(walk)
    return int(max(1, np.sum(np.maximum(np.round(gaps / typical), 1))))


def grid_shape(
    corners: np.ndarray, pitch_px: float, positions: np.ndarray | None = None
) -> tuple[int, int]:
    """Rows and columns of dots the ordered corners span.

    With the detected ``positions``, the dots along each edge are counted, which holds
    under strong perspective where the pitch differs between the two directions;
    without them the edge lengths are divided by the pitch.

    Parameters
    ----------
    corners : ndarray of shape (4, 2)
        The ROI corners (row, col) px, ordered top-left, top-right, bottom-right,
        bottom-left (:func:`order_corners`), each on a dot.
    pitch_px : float
        Grid pitch in px of this image.
    positions : ndarray of shape (K, 2), optional
        Detected dot centres (row, col) px of the whole ROI. Given, the gaps between
        dots along each edge are counted (a missing dot counts as two gaps, a fibre
        between two dots is stepped over); where opposite edges disagree, the count
        nearer the mean edge length over ``pitch_px`` wins. Omitted, the mean lengths
        of opposite edges over ``pitch_px`` are rounded.

    Returns
    -------
    n_rows, n_cols : int
        Dots along the left/right edges (grid rows) and along the top/bottom edges
        (grid columns), corners included: one more than the pitches between them.
    """
    tl, tr, br, bl = np.asarray(corners, dtype=float)
    if positions is None:
        width = 0.5 * (np.linalg.norm(tr - tl) + np.linalg.norm(br - bl))
        height = 0.5 * (np.linalg.norm(bl - tl) + np.linalg.norm(br - tr))
        return int(round(height / pitch_px)) + 1, int(round(width / pitch_px)) + 1
    pos = np.asarray(positions, dtype=float)

    def count(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> int:
        first, second = _edge_gaps(a0, a1, pos, pitch_px), _edge_gaps(b0, b1, pos, pitch_px)
        if first == second:
            return first
        # Opposite edges hold the same number of dots: where a fibre or a gap in the print
        # makes them disagree, the count nearer the edge lengths over the pitch wins.
        by_length = 0.5 * (np.linalg.norm(a1 - a0) + np.linalg.norm(b1 - b0)) / pitch_px
        return min((first, second), key=lambda n: (abs(n - by_length), -n))

    rows = count(tl, bl, tr, br)
    cols = count(tl, tr, bl, br)
    return rows + 1, cols + 1


def grid_nodes(corners: np.ndarray, n_rows: int, n_cols: int) -> np.ndarray:
    """Nodes of the bilinear patch between the ordered corners, shape (n_rows, n_cols, 2).

    Parameters
    ----------
    corners : ndarray of shape (4, 2)
        Ordered corners (top-left, top-right, bottom-right, bottom-left), (row, col) px.
    n_rows, n_cols : int
        Rows and columns of nodes.

    Returns
    -------
    ndarray of shape (n_rows, n_cols, 2)
        Each node's (row, col) px; the corners are nodes (0, 0), (0, -1), (-1, -1), (-1, 0).
    """
    tl, tr, br, bl = np.asarray(corners, dtype=float)
    v = np.linspace(0, 1, n_rows)[:, None, None]
    u = np.linspace(0, 1, n_cols)[None, :, None]
    return (1 - v) * ((1 - u) * tl + u * tr) + v * ((1 - u) * bl + u * br)


def snap_corners(
    corners: np.ndarray,
    positions: np.ndarray,
    pitch_px: float,
    *,
    threshold_given: bool = False,
) -> np.ndarray:
    """Move each ordered corner onto the nearest detected dot closer than half a pitch.

    Parameters
    ----------
    corners : ndarray of shape (4, 2)
        Ordered corners (:func:`order_corners`), (row, col) px.
    positions : ndarray of shape (K, 2)
        Detected dot centres.
    pitch_px : float
        Grid pitch in px.
    threshold_given : bool, optional
        The detection's threshold was the user's, not the automatic one: then a corner off
        the dots with most of the ROI's dots missing is the threshold's fault, not the
        corner's (an automatic threshold finds the dots; an ROI beyond the printed grid
        also leaves dots missing, and there the corner is wrong).

    Returns
    -------
    ndarray of shape (4, 2)
        The dot centre under each corner, in the corners' order.

    Raises
    ------
    ValueError
        If a corner has no dot within half a pitch: the click was not on a dot.
    """
    if len(positions) == 0:
        raise ValueError("no dots were detected near the ROI; lower --threshold or check --res")
    dist, idx = cKDTree(positions).query(corners)
    bad = np.flatnonzero(dist > 0.5 * pitch_px)
    if len(bad):
        found, expected = _dots_in_roi(corners, positions, pitch_px)
        if threshold_given and found < _FEW_DOTS * expected:
            # The corner is on a dot the threshold left out with most of the others: the
            # corner message would send the user to click again, on the same dot.
            raise ValueError(
                f"only {found} dots were found in the ROI, where its corners span about "
                f"{expected:.0f}: the threshold is too high; lower --threshold"
            )
        names = ("top-left", "top-right", "bottom-right", "bottom-left")
        k = int(bad[0])
        y, x = corners[k]
        raise CornerError(
            f"ROI {names[k]} corner at (row {y:.1f}, col {x:.1f}) is not on a dot (nearest "
            f"dot {dist[k]:.1f} px away, pitch {pitch_px:.1f} px); "
            "click the centre of a corner dot"
        )
    return positions[idx]


#: Below this fraction of the dots the ROI's corners span, the threshold missed dots.
_FEW_DOTS = 0.8


def _dots_in_roi(corners: np.ndarray, positions: np.ndarray, pitch_px: float) -> tuple[int, float]:
    """Dots of ``positions`` in the ROI grown by half a pitch, and how many it should hold.

    The expected number is Pick's theorem for a grid of spacing ``pitch_px``: area over
    the cell plus half the boundary dots plus one.
    """
    centre = corners.mean(axis=0)
    out = corners - centre
    grown = centre + out * (1 + 0.5 * pitch_px / np.linalg.norm(out, axis=1).clip(1e-9))[:, None]
    found = int(points_in_poly(positions, grown).sum())
    y, x = corners[:, 0], corners[:, 1]
    area = 0.5 * abs(np.dot(y, np.roll(x, 1)) - np.dot(x, np.roll(y, 1)))
    perimeter = np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1).sum()
    return found, area / pitch_px**2 + 0.5 * perimeter / pitch_px + 1


def quadratic_design(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The design matrix of a quadratic surface in the grid's (row, col) indices.

    Least squares with it fits node positions as a smooth function of the node, which
    predicts a node from its neighbours (the grid refit, the fast path's smooth fill).

    Parameters
    ----------
    rows, cols : ndarray
        Node indices, of one shape; scaled to [0, 1] by the callers for conditioning.

    Returns
    -------
    ndarray of shape rows.shape + (6,)
        The terms ``1, r, c, r**2, r c, c**2`` per node.
    """
    return np.stack([np.ones_like(rows), rows, cols, rows * rows, rows * cols, cols * cols], -1)


def nearest_unique(nodes: np.ndarray, positions: np.ndarray, radius: float) -> np.ndarray:
    """For each node, the index of the nearest position within ``radius`` (-1: none).

    A position claimed by several nodes goes to the nearest of them only.

    Parameters
    ----------
    nodes : ndarray of shape (N, 2)
        Predicted node positions (row, col) px.
    positions : ndarray of shape (K, 2)
        Candidate dot positions.
    radius : float
        Largest distance at which a node takes a position (px).

    Returns
    -------
    ndarray of shape (N,), int
        Index into ``positions`` per node, -1 where none is within ``radius`` or the nearest
        went to a closer node.
    """
    owner = np.full(len(nodes), -1)
    if len(positions) == 0:
        return owner
    dist, idx = cKDTree(positions).query(nodes, distance_upper_bound=radius)
    found = np.isfinite(dist)
    order = np.argsort(np.where(found, dist, np.inf))
    taken = np.zeros(len(positions), dtype=bool)
    for node in order[: int(found.sum())]:
        if not taken[idx[node]]:
            taken[idx[node]] = True
            owner[node] = idx[node]
    return owner


def _acceptance_radius(residuals: np.ndarray, pitch_px: float) -> float:
    """How far from its smooth-grid node a dot may sit, from the fit's own residuals.

    The printed grid, seen through the lens, is a smooth surface to a few hundredths of a
    pitch, so once the nodes are refitted a maximum a quarter pitch off its node is a fibre
    beside an undetected dot, not the dot: half a pitch (the paper's rule) only seeds the
    fit. Six robust sigmas of the residuals keep every real dot of a curved or tilted view.
    """
    dist = np.linalg.norm(residuals, axis=-1)
    sigma = 1.4826 * float(np.median(dist)) if len(dist) else 0.0
    return float(np.clip(6.0 * sigma, 0.2 * pitch_px, 0.5 * pitch_px))


@dataclass(frozen=True)
class GridAssignment:
    """The grid found in the first frame.

    Attributes
    ----------
    positions : ndarray of shape (R, C, 2)
        Dot centre of each node, NaN where no dot was found (or it was deleted).
    valid : ndarray of shape (R, C), bool
        Whether each node has a dot (``positions`` finite).
    nodes : ndarray of shape (R, C, 2)
        The theoretical (predicted) node positions the dots were matched to.
    """

    positions: np.ndarray
    valid: np.ndarray
    nodes: np.ndarray

    @property
    def missing(self) -> list[tuple[int, int]]:
        """The (grid_row, grid_col) of every node without a valid dot."""
        return [tuple(map(int, rc)) for rc in np.argwhere(~self.valid)]


def dot_taken(
    point: np.ndarray, node: tuple[int, int], assignment: GridAssignment, pitch_px: float
) -> tuple[int, int] | None:
    """The other node whose dot ``point`` lies on (within a quarter pitch), or None.

    A dot placed by hand there would be tracked by two nodes, and the strain between
    them would be 0: napari's grid editing and ``paperstrain project set`` refuse it.

    Parameters
    ----------
    point : array-like of shape (2,)
        (row, col) px of the first frame.
    node : (int, int)
        The (grid_row, grid_col) the point is meant for (its own dot does not count).
    assignment : GridAssignment
        The first frame's grid.
    pitch_px : float
        The grid pitch in pixels.

    Returns
    -------
    (int, int) or None
        The (grid_row, grid_col) of the other node.
    """
    others = assignment.valid.copy()
    others[node] = False
    if not others.any():
        return None
    dist = np.hypot(*(assignment.positions[others] - np.asarray(point, float)).T)
    k = int(np.argmin(dist))
    if dist[k] > 0.25 * pitch_px:
        return None
    r, c = np.argwhere(others)[k]
    return int(r), int(c)


def assign_grid(
    corners: np.ndarray,
    positions: np.ndarray,
    pitch_px: float,
    corrections: Corrections | None = None,
    forced_positions: np.ndarray | None = None,
) -> GridAssignment:
    """Assign detected dots to the nodes of the grid spanned by the ROI corners.

    Parameters
    ----------
    corners : ndarray of shape (4, 2)
        Ordered corners (:func:`order_corners`), already snapped onto dots.
    positions : ndarray of shape (K, 2)
        Sub-pixel dot centres detected in the first frame.
    pitch_px : float
        Grid pitch in px.
    corrections : Corrections, optional
        Deleted nodes are left empty; forced nodes take ``forced_positions``.
    forced_positions : ndarray of shape (len(corrections.forced), 2), optional
        The refined positions of the forced nodes (the caller refines them on the image).

    Returns
    -------
    GridAssignment

    Raises
    ------
    ValueError
        Fewer than 2 x 2 dots, or a correction outside the grid (:func:`apply_corrections`).
    """
    corrections = corrections or Corrections()
    n_rows, n_cols = grid_shape(corners, pitch_px, positions)
    if n_rows < 2 or n_cols < 2:
        raise ValueError(
            f"the ROI spans {n_rows} x {n_cols} dots at a pitch of {pitch_px:.1f} px; "
            "pick four corner dots of a grid at least 2 x 2 (check RES and pitch)"
        )
    nodes = grid_nodes(corners, n_rows, n_cols).reshape(-1, 2)
    rr, cc = np.divmod(np.arange(n_rows * n_cols), n_cols)
    design = quadratic_design(rr / max(n_rows - 1, 1), cc / max(n_cols - 1, 1))
    radius = 0.5 * pitch_px
    for _ in range(4):
        owner = nearest_unique(nodes, positions, radius)
        hit = owner >= 0
        if hit.sum() < 2 * design.shape[1]:
            break
        coef, *_ = np.linalg.lstsq(design[hit], positions[owner[hit]], rcond=None)
        nodes = design @ coef
        radius = _acceptance_radius(positions[owner[hit]] - nodes[hit], pitch_px)
    owner = nearest_unique(nodes, positions, radius)
    grid = np.full((n_rows * n_cols, 2), np.nan)
    grid[owner >= 0] = positions[owner[owner >= 0]]
    nodes = nodes.reshape(n_rows, n_cols, 2)
    grid = grid.reshape(n_rows, n_cols, 2)
    grid = apply_corrections(grid, corrections, forced_positions, nodes, pitch_px)
    valid = np.isfinite(grid).all(axis=-1)
    return GridAssignment(grid, valid, nodes)
