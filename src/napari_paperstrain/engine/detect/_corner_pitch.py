"""The number of dots along each ROI edge, counted from the four corner clicks.

The spectral estimate of :mod:`._resolution` sees the whole ROI; when the dots are tiny
and faint, a strong paper texture or a coarse print can outweigh them and the lattice it
finds is not the grid's. The user's four clicks carry what the spectrum lacks: each is
within a quarter pitch of a dot, and the dots between two corners are evenly spaced along
a straight edge. So the grid is the count ``n`` for which ``n + 1`` evenly spaced points
along the two opposite edges all sit on dark dots while the ``n`` points half-way between
them sit on paper. Twice the true count puts every other point on paper; half of it puts
the half-way points on dots; one more or one less walks the points off the dots towards
the middle of the edge. An odd fraction of the count scores as high along an edge; the
2-D :func:`grid_contrast` tells them apart.

Each of the two estimates fails now and then on faint, tiny dots (the spectrum to paper
texture, the edge count to a fibre on an edge), rarely on the same image, so when they
disagree, the one whose pitch makes the detected dots a lattice wins (:func:`_regularity`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

__all__ = ["count_gaps", "grid_contrast", "pitch_from_corners", "resolution_from_roi"]

_MIN_PITCH = 3.5  # px, as the spectral estimate


def _darkest_near(smooth: NDArray, points: NDArray, radius: float) -> NDArray:
    """Lowest smoothed grey value within ``radius`` px of each point (bilinear samples)."""
    step = max(0.75, radius / 6)
    r = np.arange(-radius, radius + 1e-9, step)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    disc = np.hypot(dy, dx) <= radius + 1e-9
    offsets = np.stack([dy[disc], dx[disc]], axis=1)
    where = points[:, None, :] + offsets[None, :, :]
    values = ndi.map_coordinates(smooth, where.reshape(-1, 2).T, order=1, mode="nearest")
    return values.reshape(len(points), len(offsets)).min(axis=1)


class _Smoothed:
    """The crop smoothed at a few scales: dot centres are darkest at about a tenth of a pitch."""

    def __init__(self, crop: NDArray) -> None:
        self.crop = crop
        self.levels: dict[int, NDArray] = {}

    def at(self, pitch_px: float) -> NDArray:
        level = max(0, int(round(np.log(max(0.1 * pitch_px, 0.8) / 0.8) / np.log(1.5))))
        if level not in self.levels:
            self.levels[level] = ndi.gaussian_filter(self.crop, 0.8 * 1.5**level)
        return self.levels[level]


def _snap(smooth: NDArray, point: NDArray, radius: float) -> NDArray:
    """The darkest sample within ``radius`` of ``point``: the click moved onto its dot."""
    step = max(0.5, radius / 8)
    r = np.arange(-radius, radius + 1e-9, step)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    disc = np.hypot(dy, dx) <= radius + 1e-9
    where = point + np.stack([dy[disc], dx[disc]], axis=1)
    values = ndi.map_coordinates(smooth, where.T, order=1, mode="nearest")
    return where[np.argmin(values)]


def _score(smoothed: _Smoothed, edges: list[tuple[NDArray, NDArray]], n: int) -> float:
    """Paper at the half-way points minus darkness at the dots, mean over both edges."""
    paper_all, dots_all = [], []
    for a, b in edges:
        pitch = np.linalg.norm(b - a) / n
        smooth = smoothed.at(pitch)
        # The clicks are within a quarter pitch of their dots: at the right count they
        # move onto the dot centres, which puts the half-way points on paper.
        a, b = _snap(smooth, a, 0.25 * pitch), _snap(smooth, b, 0.25 * pitch)
        t = np.linspace(0.0, 1.0, 2 * n + 1)[:, None]
        points = a + t * (b - a)
        # Darkness is read at one light smoothing for every count: smoothing with the
        # pitch would fade small dots more at small counts and favour twice the count.
        light = smoothed.at(0.0)
        dots = _darkest_near(light, points[0::2], 0.15 * pitch)
        paper = ndi.map_coordinates(light, points[1::2].T, order=1, mode="nearest")
        paper_all.append(paper)
        dots_all.append(dots)
    paper, dots = np.concatenate(paper_all), np.concatenate(dots_all)
    # In units of the (common) grey-level spread, as a t statistic: a small count, whose
    # wide search radii find something dark anywhere, has few samples to show for it.
    return float((paper.mean() - dots.mean()) / np.sqrt(1 / len(paper) + 1 / len(dots)))


def count_gaps(smoothed: _Smoothed, edges: list[tuple[NDArray, NDArray]]) -> list[int]:
    """Candidate numbers of pitches between the corners of two opposite edges.

    Every count scoring within half of the best is a candidate (an odd fraction of the
    true count, every third dot with paper half-way, comes close on a fibrous edge);
    :func:`grid_contrast` over the whole ROI chooses.

    Parameters
    ----------
    smoothed : _Smoothed
        The crop around the ROI, smoothed at the scale each candidate pitch needs.
    edges : list of (ndarray of shape (2,), ndarray of shape (2,))
        Two opposite edges of the ROI, each as its two corners (row, col) in the crop.

    Returns
    -------
    list of int
        Up to six candidate counts of pitches along those edges, the best scoring first.
    """
    shortest = min(np.linalg.norm(b - a) for a, b in edges)
    n_max = max(1, int(shortest / _MIN_PITCH))
    scores = np.array([_score(smoothed, edges, n) for n in range(1, n_max + 1)])
    near = np.flatnonzero(scores >= 0.5 * scores.max()) + 1
    return [int(n) for n in near[np.argsort(scores[near - 1])[::-1][:6]]]


def pitch_from_corners(image: NDArray, corners: NDArray) -> tuple[float, tuple[int, int]]:
    """Mean grid pitch (px) and the grid's (rows, cols) from the four corner dots.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey frame, dark dots on bright paper.
    corners : ndarray of shape (4, 2)
        Ordered corners (top-left, top-right, bottom-right, bottom-left), each within a
        quarter pitch of a corner dot.

    Returns
    -------
    pitch_px : float
        Mean of the four edge lengths over their counts of pitches.
    shape : (int, int)
        Dots along the columns and along the rows of the grid.
    """
    tl, tr, br, bl = np.asarray(corners, dtype=float)
    r0, c0 = np.floor(np.min(corners, axis=0)).astype(int) - 4
    r1, c1 = np.ceil(np.max(corners, axis=0)).astype(int) + 5
    r0, c0 = max(r0, 0), max(c0, 0)
    crop = np.asarray(image, dtype=np.float32)[r0:r1, c0:c1]
    smooth = _Smoothed(crop)
    shift = np.array([r0, c0], dtype=float)
    tl, tr, br, bl = tl - shift, tr - shift, br - shift, bl - shift
    col_counts = count_gaps(smooth, [(tl, tr), (bl, br)])
    row_counts = count_gaps(smooth, [(tl, bl), (tr, br)])
    corners_crop = np.array([tl, tr, br, bl])
    n_rows, n_cols = max(
        ((r, c) for r in row_counts for c in col_counts),
        key=lambda rc: grid_contrast(crop, corners_crop, (rc[0] + 1, rc[1] + 1)),
    )
    # The clicks are a quarter pitch off at worst: the dots' own centres fix the pitch.
    rough = 0.5 * (np.linalg.norm(tr - tl) / n_cols + np.linalg.norm(bl - tl) / n_rows)
    tl, tr, br, bl = (_snap(smooth.at(rough), p, 0.3 * rough) for p in (tl, tr, br, bl))
    lengths = [
        np.linalg.norm(tr - tl) / n_cols,
        np.linalg.norm(br - bl) / n_cols,
        np.linalg.norm(bl - tl) / n_rows,
        np.linalg.norm(br - tr) / n_rows,
    ]
    return float(np.mean(lengths)), (n_rows + 1, n_cols + 1)


def grid_contrast(image: NDArray, corners: NDArray, shape: tuple[int, int]) -> float:
    """How well a grid of ``shape`` dots between the corners fits the image: a t statistic.

    The darkness at every node of the bilinear patch against the paper at every cell
    centre, as a two-sample t statistic: a grid with every third dot has the same contrast on fewer
    samples and one with twice the dots half the contrast, so both score lower.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey image, dark dots on bright paper.
    corners : ndarray of shape (4, 2)
        Ordered corners (top-left, top-right, bottom-right, bottom-left), (row, col) px.
    shape : (int, int)
        Dots along the columns and along the rows of the candidate grid.

    Returns
    -------
    float
        The t statistic (paper brighter than dots scores positive); ``-inf`` for a grid
        of fewer than 2 x 2 dots.
    """
    tl, tr, br, bl = np.asarray(corners, dtype=float)
    n_rows, n_cols = shape
    if n_rows < 2 or n_cols < 2:
        return -np.inf
    pitch = 0.5 * (np.linalg.norm(tr - tl) / (n_cols - 1) + np.linalg.norm(bl - tl) / (n_rows - 1))
    light = ndi.gaussian_filter(np.asarray(image, dtype=np.float32), 0.8)

    def patch(v: NDArray, u: NDArray) -> NDArray:
        v, u = v[:, None, None], u[None, :, None]
        return ((1 - v) * ((1 - u) * tl + u * tr) + v * ((1 - u) * bl + u * br)).reshape(-1, 2)

    nodes = patch(np.linspace(0, 1, n_rows), np.linspace(0, 1, n_cols))
    centres = patch(
        (np.arange(n_rows - 1) + 0.5) / (n_rows - 1), (np.arange(n_cols - 1) + 0.5) / (n_cols - 1)
    )
    dots = _darkest_near(light, nodes, 0.2 * pitch)
    paper = ndi.map_coordinates(light, centres.T, order=1, mode="nearest")
    # One spread for every candidate (the grey levels' over the ROI's box): the samples'
    # own spread is meaningless for a grid of 2 x 2 dots.
    lo, hi = np.floor(nodes.min(axis=0)).astype(int), np.ceil(nodes.max(axis=0)).astype(int)
    box = light[max(lo[0], 0) : hi[0] + 1, max(lo[1], 0) : hi[1] + 1]
    spread = (box.std() + 1e-9) * np.sqrt(1 / len(paper) + 1 / len(dots))
    return float((paper.mean() - dots.mean()) / spread)


def resolution_from_roi(
    image: NDArray, corners: NDArray, pitch_mm: float, mask: NDArray | None = None
) -> float:
    """RES (px/mm) inside the ROI: the spectral estimate, checked against the corners.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        First frame.
    corners : ndarray of shape (4, 2)
        Ordered corner clicks, each within a quarter pitch of a corner dot.
    pitch_mm : float
        Printed pitch.
    mask : ndarray of bool, optional
        The ROI (with a margin) for the spectral estimate.

    Returns
    -------
    float
        The spectral RES where the counts of pitches it implies along the ROI edges agree
        with the corners' own count; otherwise the RES at which the detected dots form a
        lattice of that pitch more often (:func:`_regularity`).

    Raises
    ------
    ValueError
        If neither estimate finds a grid.
    """
    from napari_paperstrain.engine.detect._resolution import NO_GRID_MESSAGE, estimate_pitch

    corners = np.asarray(corners, dtype=float)
    try:
        spectral = estimate_pitch(image, mask)[0]
    except ValueError:
        spectral = None
    try:
        from_corners, shape = pitch_from_corners(image, corners)
    except ValueError:
        from_corners, shape = None, None
    if spectral is None and from_corners is None:
        raise ValueError(NO_GRID_MESSAGE)
    if spectral is None or from_corners is None:
        return (spectral or from_corners) / pitch_mm
    tl, tr, _, bl = corners
    implied = (
        int(round(np.linalg.norm(bl - tl) / spectral)) + 1,
        int(round(np.linalg.norm(tr - tl) / spectral)) + 1,
    )
    if implied == shape or _regularity(image, corners, spectral) >= _regularity(
        image, corners, from_corners
    ):
        return spectral / pitch_mm
    return from_corners / pitch_mm


def _regularity(image: NDArray, corners: NDArray, pitch_px: float) -> float:
    """Share of the dots found at ``pitch_px`` in the ROI with lattice neighbours at it.

    Dots detected with the filter of the right pitch form the printed lattice: most have
    two or more neighbours one pitch away. At a wrong pitch the filter picks texture,
    noise or a sub-lattice of blobs, whose spacings are not that pitch. This referee
    does not lean on the clicks, which may be off the dots (that error comes later).
    """
    from scipy.spatial import cKDTree

    from napari_paperstrain.engine.detect._dots import detect_dots

    lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
    try:
        # RES = 1 px/mm makes every "mm" argument a px value: dots a quarter of the
        # candidate pitch across, at a pitch of pitch_px. The true RES is what is being
        # decided here, so the detection is set up in pixels alone.
        found = detect_dots(image, 1.0, 0.25 * pitch_px, pitch_mm=pitch_px, bbox=(*lo, *hi))
    except ValueError:
        return 0.0
    if len(found.positions) < 4:
        return 0.0
    near = cKDTree(found.positions).query(found.positions, k=5)[0][:, 1:]
    at_pitch = (np.abs(near / pitch_px - 1) < 0.15).sum(axis=1)
    return float(np.mean(at_pitch >= 2))
