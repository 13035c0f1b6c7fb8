"""The homography between the printed square grid and the image, and the camera tilt.

Low-level half of :mod:`.geometry` (which re-exports everything public here): the
robust least-squares fit shared by the homography and the lens-distortion estimate, the
pinhole decomposition of the homography, and the projective prediction of grid nodes.
Coordinates are (row, col) px in the image and (y, x) mm in the sample plane.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from skimage.measure import ransac
from skimage.transform import ProjectiveTransform

__all__ = ["GridHomography", "Tilt", "fit_homography", "predict_nodes"]

#: The lens terms :func:`estimate_distortion` can fit: radial k1, k2, tangential p1, p2.
TERMS = ("k1", "k2", "p1", "p2")


def apply_homography(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The homography ``matrix`` on points (..., 2); NaN stays NaN.

    Parameters
    ----------
    matrix : ndarray of shape (3, 3)
        The homography, acting on (first, second) coordinates as given.
    points : ndarray of shape (..., 2)
        The points.

    Returns
    -------
    ndarray of shape (..., 2)
        The mapped points.
    """
    p = np.asarray(points, dtype=float)
    w = p @ matrix[2, :2] + matrix[2, 2]
    return (p @ matrix[:2, :2].T + matrix[:2, 2]) / w[..., None]


def dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares homography src -> dst (any coordinate order, applied consistently).

    Parameters
    ----------
    src, dst : ndarray of shape (K, 2)
        Corresponding points, K >= 4.

    Returns
    -------
    ndarray of shape (3, 3)
        The homography mapping ``src`` onto ``dst``.

    Raises
    ------
    ValueError
        Degenerate (collinear) points.
    """
    if hasattr(ProjectiveTransform, "from_estimate"):  # scikit-image >= 0.26
        t = ProjectiveTransform.from_estimate(src, dst)
        ok = bool(t)
    else:  # pragma: no cover - older scikit-image
        t = ProjectiveTransform()
        ok = t.estimate(src, dst)
    if not ok:
        raise ValueError("the grid points are degenerate (collinear): no homography fits them")
    return np.asarray(t.params, dtype=float)


def distort_normalised(n: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Brown-Conrady on normalised (row, col) offsets; x = col, y = row as in OpenCV."""
    y, x = n[..., 0], n[..., 1]
    r2 = x * x + y * y
    radial = 1 + k[0] * r2 + k[1] * r2 * r2
    xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x)
    yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y
    return np.stack([yd, xd], axis=-1)


def nodes_mm(shape: tuple[int, int], pitch_mm: float) -> np.ndarray:
    """The printed grid's nodes in the sample plane, node (0, 0) at the origin.

    Parameters
    ----------
    shape : (int, int)
        Rows and columns of the grid.
    pitch_mm : float
        Printed grid pitch in mm.

    Returns
    -------
    ndarray of shape (rows, cols, 2)
        (y, x) mm of each node: ``(row, col) * pitch_mm``.
    """
    rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]]
    return np.stack([rr, cc], axis=-1) * float(pitch_mm)


def image_frame(image_shape: tuple | None, p: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and half-diagonal (px) normalising the image; the points' own without a shape."""
    if image_shape is not None:
        return (np.asarray(image_shape[:2], float) - 1) / 2, float(np.hypot(*image_shape[:2]) / 2)
    return p.mean(axis=0), float(np.abs(p - p.mean(axis=0)).max())


def robust_fit(
    q: np.ndarray,
    p: np.ndarray,
    centre: np.ndarray,
    scale: float,
    terms: Sequence[str],
    h0: np.ndarray,
    inliers: np.ndarray,
    floor_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Homography (mm -> px) plus distortion ``terms`` by LSQ in px, trimming outliers.

    Returns (H, k, residual vectors px for all points, inliers).
    """
    qc, qs = q.mean(axis=0), np.abs(q - q.mean(axis=0)).max()
    tq = np.array([[1 / qs, 0, -qc[0] / qs], [0, 1 / qs, -qc[1] / qs], [0, 0, 1]])
    tp = np.array([[1 / scale, 0, -centre[0] / scale], [0, 1 / scale, -centre[1] / scale]])
    tp = np.vstack([tp, [0, 0, 1]])
    hn = tp @ h0 @ np.linalg.inv(tq)
    x0 = np.concatenate([(hn / hn[2, 2]).ravel()[:8], np.zeros(len(terms))])
    qn, pn = apply_homography(tq, q), apply_homography(tp, p)
    slots = [TERMS.index(t) for t in terms]

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = np.zeros(4)
        k[slots] = x[8:]
        return np.append(x[:8], 1.0).reshape(3, 3), k

    def model(x: np.ndarray, sel: np.ndarray | slice) -> np.ndarray:
        h, k = unpack(x)
        return (distort_normalised(apply_homography(h, qn[sel]), k) - pn[sel]) * scale

    for _ in range(4):
        x0 = least_squares(lambda x, s=inliers: model(x, s).ravel(), x0, method="lm").x
        res = model(x0, slice(None))
        norm = np.hypot(*res.T)
        # Rayleigh median is 1.18 sigma; 4 sigma keeps the whole of a true distortion field.
        new = norm <= max(4 * np.median(norm[inliers]) / 1.1774, floor_px)
        if np.array_equal(new, inliers) or new.sum() < 4 + len(terms):
            break
        inliers = new
    h, k = unpack(x0)
    return np.linalg.inv(tp) @ h @ tq, k, res, inliers


@dataclass(frozen=True)
class Tilt:
    """Camera tilt implied by a homography: ``R = Ry(about_y) Rx(about_x)``, degrees.

    Attributes
    ----------
    about_x, about_y : float
        Rotation of the optical axis about the image's x (columns) and y (rows) axes,
        degrees.
    total : float
        Angle between the optical axis and the sample normal, degrees.
    focal_px : float
        The focal length used, px.
    focal_estimated : bool
        Whether ``focal_px`` was found from the homography (False: given, or the image
        diagonal assumed).
    distance_mm : float
        Depth of the grid's node (0, 0) along the optical axis, mm, for that focal length.
    """

    about_x: float
    about_y: float
    total: float
    focal_px: float
    focal_estimated: bool
    distance_mm: float


@dataclass(frozen=True, eq=False)
class GridHomography:
    """The homography between the sample plane (y, x) mm and the image (row, col) px.

    Attributes
    ----------
    matrix : ndarray (3, 3)
        Plane (y, x, 1) mm to image (row, col, 1) px, homogeneous.
    pitch_mm : float
    residual_px : float
        RMS reprojection residual of the fitted nodes (inliers), px.
    residuals : ndarray (R, C, 2)
        Measured minus predicted position of each node, px (NaN where missing).
    inliers : ndarray (R, C) bool
        Nodes used in the fit (gross outliers such as a fibre taken for a dot are not).
    image_shape : tuple or None
        Frame (rows, cols); the principal point of :meth:`tilt_deg` is its centre.
    """

    matrix: np.ndarray
    pitch_mm: float
    residual_px: float
    residuals: np.ndarray
    inliers: np.ndarray
    image_shape: tuple[int, int] | None = None

    def to_plane(self, points_px: np.ndarray) -> np.ndarray:
        """Image (row, col) px of shape (..., 2) to sample-plane (y, x) mm.

        Parameters
        ----------
        points_px : ndarray of shape (..., 2)
            Image points (row, col) px, lens-corrected where a lens applies.

        Returns
        -------
        ndarray of shape (..., 2)
            (y, x) mm in the sample plane, from node (0, 0).
        """
        return apply_homography(np.linalg.inv(self.matrix), points_px)

    def to_image(self, plane_mm: np.ndarray) -> np.ndarray:
        """Sample-plane (y, x) mm of shape (..., 2) to image (row, col) px.

        Parameters
        ----------
        plane_mm : ndarray of shape (..., 2)
            (y, x) mm in the sample plane.

        Returns
        -------
        ndarray of shape (..., 2)
            Image points (row, col) px.
        """
        return apply_homography(self.matrix, plane_mm)

    def tilt_deg(self, focal_px: float | None = None) -> Tilt:
        """Angles between the optical axis and the sample normal.

        Parameters
        ----------
        focal_px : float, optional
            Focal length in px. Estimated when omitted from the constraints that the two
            plane axes are orthogonal and of equal length after ``K^-1`` (one view fixes
            ``f`` once the principal point is known); if the view is too close to
            fronto-parallel for that, the image diagonal (a 53 degree lens) is assumed and
            ``focal_estimated`` is False.

        Returns
        -------
        Tilt
            The angles, with the focal length used and the distance to the grid.

        Raises
        ------
        ValueError
            The homography was fitted without the image shape.
        """
        if self.image_shape is None:
            raise ValueError("tilt needs the image shape: fit_homography(..., image_shape=)")
        cy, cx = (np.asarray(self.image_shape[:2], float) - 1) / 2
        swap = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1.0]])
        # Plane (x, y) -> image (u, v) about the principal point: right-handed camera.
        h = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]]) @ swap @ self.matrix @ swap
        h = h / np.linalg.norm(h[:, :2])
        diag = float(np.hypot(*self.image_shape[:2]))
        estimated = focal_px is None
        if estimated:
            a = np.array(
                [
                    h[0, 0] * h[0, 1] + h[1, 0] * h[1, 1],
                    h[0, 0] ** 2 + h[1, 0] ** 2 - h[0, 1] ** 2 - h[1, 1] ** 2,
                ]
            )
            b = np.array([h[2, 0] * h[2, 1], h[2, 0] ** 2 - h[2, 1] ** 2])
            w = -(a @ b) / (a @ a)
            focal_px = 1 / np.sqrt(w) if w > 0 else np.inf
            if not 0.1 * diag < focal_px < 20 * diag:
                focal_px, estimated = diag, False
        m = np.diag([1 / focal_px, 1 / focal_px, 1.0]) @ h
        lam = 2 / (np.linalg.norm(m[:, 0]) + np.linalg.norm(m[:, 1]))
        lam *= np.sign(m[2, 2])  # the plane lies in front of the camera
        r = lam * m[:, :2]
        u, _, vt = np.linalg.svd(np.column_stack([r, np.cross(r[:, 0], r[:, 1])]))
        n = (u @ vt)[:, 2]
        return Tilt(
            about_x=float(np.degrees(np.arcsin(np.clip(-n[1], -1, 1)))),
            about_y=float(np.degrees(np.arctan2(n[0], n[2]))),
            total=float(np.degrees(np.arccos(np.clip(abs(n[2]), 0, 1)))),
            focal_px=float(focal_px),
            focal_estimated=bool(estimated),
            distance_mm=float(lam * m[2, 2]),
        )


def prepare_grid(
    grid_positions: ArrayLike, pitch_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    g = np.asarray(grid_positions, dtype=float)
    if g.ndim != 3 or g.shape[-1] != 2:
        raise ValueError(f"grid positions must be (rows, cols, 2); got shape {g.shape}")
    ok = np.isfinite(g).all(axis=-1)
    if ok.sum() < 6:
        raise ValueError(f"only {int(ok.sum())} grid dots found: a homography needs at least 6")
    spacing = np.linalg.norm(np.diff(g, axis=1), axis=-1)
    spacing = np.concatenate(
        [spacing.ravel(), np.linalg.norm(np.diff(g, axis=0), axis=-1).ravel()]
    )
    return g, ok, nodes_mm(g.shape[:2], pitch_mm)[ok], g[ok], float(np.nanmedian(spacing))


def _homography_from(
    g: np.ndarray,
    ok: np.ndarray,
    h: np.ndarray,
    k_inl: np.ndarray,
    res: np.ndarray,
    pitch_mm: float,
    image_shape: tuple | None,
) -> GridHomography:
    residuals = np.full(g.shape, np.nan)
    residuals[ok] = -res
    inliers = np.zeros(ok.shape, bool)
    inliers[ok] = k_inl
    rms = float(np.sqrt(np.mean(np.sum(res[k_inl] ** 2, axis=1))))
    shape = None if image_shape is None else tuple(int(v) for v in image_shape[:2])
    return GridHomography(h, float(pitch_mm), rms, residuals, inliers, shape)


def fit_homography(
    grid_positions: np.ndarray, pitch_mm: float = 1.0, image_shape: tuple | None = None
) -> GridHomography:
    """The homography from the first frame's grid to the printed square grid.

    Parameters
    ----------
    grid_positions : ndarray (R, C, 2)
        Dot centres (row, col) px of the grid nodes, NaN where missing.
    pitch_mm : float
        Printed pitch; node (r, c) is put at (r * pitch, c * pitch) mm.
    image_shape : tuple, optional
        Frame shape, for :meth:`GridHomography.tilt_deg`.

    Returns
    -------
    GridHomography

    Notes
    -----
    RANSAC on 4-node samples (threshold a tenth of the image pitch) rejects gross
    outliers; the inliers are then fitted by least squares of the reprojection error in
    px (not the algebraic error of the DLT, which weights the far side of a tilted grid
    less), and nodes beyond 4 robust sigma are trimmed.
    """
    g, ok, q, p, pitch_px = prepare_grid(grid_positions, pitch_mm)
    model, inl = ransac(
        (q, p),
        ProjectiveTransform,
        min_samples=4,
        residual_threshold=0.1 * pitch_px,
        max_trials=200,
        rng=0,
    )
    if model is None or inl is None or inl.sum() < 6:
        inl = np.ones(len(q), bool)
    h0 = dlt(q[inl], p[inl])
    centre, scale = image_frame(image_shape, p)
    h, _, res, inl = robust_fit(q, p, centre, scale, (), h0, inl, 0.02 * pitch_px)
    return _homography_from(g, ok, h, inl, res, pitch_mm, image_shape)


def predict_nodes(corners_px: np.ndarray, n_rows: int, n_cols: int) -> np.ndarray:
    """Grid nodes where the homography through the four corner dots puts them.

    Parameters
    ----------
    corners_px : ndarray (4, 2)
        Corner dots (row, col) ordered top-left, top-right, bottom-right, bottom-left
        (:func:`~.grid.order_corners`).
    n_rows, n_cols : int
        Dots along the columns and the rows of the grid.

    Returns
    -------
    ndarray (n_rows, n_cols, 2)
        Unlike the bilinear patch of :func:`~.grid.grid_nodes`, exact for any pinhole
        view of a flat grid: perspective shrinks the far rows' spacing, which a bilinear
        patch spreads evenly (a node error of ~tilt * grid size / focal length).
    """
    if n_rows < 2 or n_cols < 2:
        raise ValueError(f"a grid needs at least 2 x 2 nodes; got {n_rows} x {n_cols}")
    unit = np.array([[0, 0], [0, n_cols - 1], [n_rows - 1, n_cols - 1], [n_rows - 1, 0]], float)
    h = dlt(unit, np.asarray(corners_px, dtype=float))
    return apply_homography(h, nodes_mm((n_rows, n_cols), 1.0))
