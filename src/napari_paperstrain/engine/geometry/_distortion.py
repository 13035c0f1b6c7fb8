"""Camera geometry from the printed grid: perspective, lens distortion, automatic set-up.

The method (section 2.2, eq. 4) maps pixels to millimetres with one scale ``S``, which
holds only when the optical axis is normal to the sample and the lens is free of
distortion. The printed grid is a known square lattice, so the camera's view of it can
be measured instead of assumed:

* :func:`fit_homography` maps image (row, col) px to the sample plane (y, x) mm, node
  (r, c) of the first frame sitting at (r, c) * pitch; every frame's markers go through
  :meth:`GridHomography.to_plane` instead of eq. 4. A tilt changes the image scale across
  the view, so a sample moving under a single scale shows strain it does not have; the
  plane coordinates do not;
* :func:`estimate_distortion` fits the grid's departure from a projective square grid
  with a Brown-Conrady lens (radial k1, k2, tangential p1, p2 about the image centre)
  jointly with the homography; :meth:`Distortion.undistort` corrects marker coordinates,
  never the image, so no resampling touches the sub-pixel centres;
* :meth:`GridHomography.tilt_deg` decomposes the homography with a pinhole camera whose
  principal point is the image centre and whose focal length comes from the two
  orthogonality constraints of one view of a plane (Zhang, 2000), unless given;
* :func:`predict_nodes` and :func:`assign_projective` put the first-frame nodes where
  the homography through the four corners puts them, which holds on strongly tilted
  views; :func:`propose_roi` finds the grid and its corners with no corners given;
* :func:`quality_report` says when the method's assumptions are violated.

The homography and lattice machinery live in :mod:`._homography` and :mod:`._lattice`;
everything public is importable from here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from napari_paperstrain.engine.geometry._homography import (
    TERMS,
    GridHomography,
    Tilt,
    apply_homography,
    distort_normalised,
    dlt,
    fit_homography,
    image_frame,
    nodes_mm,
    predict_nodes,
    prepare_grid,
    robust_fit,
)
from napari_paperstrain.engine.grid import (
    Corrections,
    GridAssignment,
    apply_corrections,
    grid_shape,
    nearest_unique,
    order_corners,
)

__all__ = [
    "Distortion",
    "GridHomography",
    "Tilt",
    "assign_projective",
    "estimate_distortion",
    "fit_homography",
    "predict_nodes",
    "quality_report",
]

# Limits of quality_report's warnings.
TILT_LIMIT_DEG = 2.0
# Dot-centre noise from paper texture and fibres is ~0.05-0.1 px RMS and constant through
# a test (it cancels in displacements): only more than that says the view is not a grid.
RESIDUAL_LIMIT_PX = 0.1
GRADIENT_LIMIT = 10e-6  # apparent strain of a 1 mm rigid motion
PITCH_LIMIT = 0.01


@dataclass(frozen=True, eq=False)
class Distortion:
    """Brown-Conrady lens distortion about the image centre, radius over the half-diagonal.

    ``distort`` maps ideal (pinhole) image points to where the lens puts them; the
    homography of the same joint fit is ``homography`` (ideal points to the plane).

    Attributes
    ----------
    k1, k2 : float
        Radial terms, of the radius over ``scale_px``.
    p1, p2 : float
        Tangential (decentring) terms.
    centre : ndarray of shape (2,)
        Distortion centre (row, col) px: the image centre.
    scale_px : float
        The half-diagonal of the image (px) that normalises radii.
    homography : GridHomography or None
        The homography fitted jointly, ideal points to the plane; None only while a
        calibrated lens waits for its homography.
    residual_px : float
        RMS residual of the joint fit over the grid's nodes, px; NaN for a lens given.
    """

    k1: float
    k2: float
    p1: float
    p2: float
    centre: np.ndarray
    scale_px: float
    homography: GridHomography
    residual_px: float

    @property
    def coefficients(self) -> np.ndarray:
        """The lens coefficients (k1, k2, p1, p2) as one array."""
        return np.array([self.k1, self.k2, self.p1, self.p2])

    def distort(self, points_px: np.ndarray) -> np.ndarray:
        """Ideal (row, col) px to observed (distorted) px.

        Parameters
        ----------
        points_px : ndarray of shape (..., 2)
            Ideal (pinhole) image points (row, col) px.

        Returns
        -------
        ndarray of shape (..., 2)
            Where the lens puts them, px.
        """
        n = (np.asarray(points_px, float) - self.centre) / self.scale_px
        return distort_normalised(n, self.coefficients) * self.scale_px + self.centre

    def undistort(self, points_px: np.ndarray) -> np.ndarray:
        """Observed (row, col) px of shape (..., 2) to ideal px (the inverse of ``distort``).

        Parameters
        ----------
        points_px : ndarray of shape (..., 2)
            Observed image points (row, col) px.

        Returns
        -------
        ndarray of shape (..., 2)
            The ideal points, by fixed-point iteration to 1e-13 of the normalised radius.
        """
        d = (np.asarray(points_px, float) - self.centre) / self.scale_px
        u, k = d.copy(), self.coefficients
        # Fixed-point iteration: contracts as long as the lens changes scale by < 100 %.
        for _ in range(200):
            step = d - distort_normalised(u, k)
            u = u + step
            if not np.nanmax(np.abs(step), initial=0.0) > 1e-13:
                break
        return u * self.scale_px + self.centre

    def max_shift_px(self, image_shape: tuple) -> float:
        """Largest displacement the lens causes inside an image of ``image_shape``.

        Parameters
        ----------
        image_shape : tuple
            Shape of the image (rows, cols, ...).

        Returns
        -------
        float
            The largest shift over a 41 x 41 lattice of points covering the image, px.
        """
        m, n = image_shape[:2]
        pts = np.stack(
            np.meshgrid(np.linspace(0, m - 1, 41), np.linspace(0, n - 1, 41), indexing="ij"),
            axis=-1,
        )
        return float(np.max(np.linalg.norm(self.distort(pts) - pts, axis=-1)))


def estimate_distortion(
    grid_positions: np.ndarray,
    pitch_mm: float,
    image_shape: tuple,
    terms: tuple[str, ...] = TERMS,
) -> Distortion:
    """Lens distortion from the first frame's grid (joint fit with the homography).

    Parameters
    ----------
    grid_positions : ndarray (R, C, 2)
        Dot centres (row, col) px, NaN where missing.
    pitch_mm : float
        Printed grid pitch in mm.
    image_shape : tuple
        Frame shape: the distortion centre is its centre, radii are over its half-diagonal.
    terms : tuple of str
        Which of ``"k1", "k2", "p1", "p2"`` are free; the others stay zero. One view of a
        small grid near the centre constrains k2 and p1, p2 poorly: fit ``("k1",)`` then.

    Returns
    -------
    Distortion
        The lens, with the homography refitted on the corrected points (the one the
        pipeline applies to undistorted markers) and the joint fit's RMS residual.

    Raises
    ------
    ValueError
        An unknown term, or fewer than 6 grid dots.
    """
    bad = set(terms) - set(TERMS)
    if bad:
        raise ValueError(f"unknown distortion terms {sorted(bad)}; use some of {TERMS}")
    terms = tuple(t for t in TERMS if t in terms)
    g, ok, q, p, pitch_px = prepare_grid(grid_positions, pitch_mm)
    first = fit_homography(g, pitch_mm, image_shape)
    centre, scale = image_frame(image_shape, p)
    inl = first.inliers[ok]
    _, k, res, inl = robust_fit(q, p, centre, scale, terms, first.matrix, inl, 0.02 * pitch_px)
    rms = float(np.sqrt(np.mean(np.sum(res[inl] ** 2, axis=1))))
    lens = Distortion(*map(float, k), centre, scale, first, rms)
    # Refit on corrected points: the homography the pipeline applies to undistorted markers.
    hom = fit_homography(lens.undistort(g), pitch_mm, image_shape)
    return Distortion(*map(float, k), centre, scale, hom, rms)


def assign_projective(
    corners: np.ndarray,
    positions: np.ndarray,
    pitch_px: float,
    corrections: Corrections | None = None,
    forced_positions: np.ndarray | None = None,
    shape: tuple[int, int] | None = None,
) -> GridAssignment:
    """First-frame assignment with projective nodes (for strongly tilted views).

    A drop-in for :func:`~.grid.assign_grid` (same arguments, same corrections), but the
    nodes come from :func:`predict_nodes` and are re-predicted by the homography fitted
    to the dots already assigned: the bilinear start of ``assign_grid`` is off by more
    than half a pitch on a 12 x 16 grid seen 15 degrees from its normal.

    Parameters
    ----------
    corners : ndarray (4, 2)
        Corner dots (row, col), any order, on dots.
    positions : ndarray (K, 2)
        Detected dot centres (:func:`~.detect.detect_dots`).
    pitch_px : float
        Pitch in px (matching radius: half of it).
    corrections, forced_positions : optional
        As for :func:`~.grid.assign_grid`.
    shape : (n_rows, n_cols), optional
        Counted along the edges (:func:`~.grid.grid_shape`) when omitted.

    Returns
    -------
    GridAssignment
        As :func:`~.grid.assign_grid` gives it, the nodes from the homography.
    """
    ordered = order_corners(corners)
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    n_rows, n_cols = shape or grid_shape(ordered, pitch_px, pos)
    nodes = predict_nodes(ordered, n_rows, n_cols).reshape(-1, 2)
    plane = nodes_mm((n_rows, n_cols), 1.0).reshape(-1, 2)
    for _ in range(3):
        owner = nearest_unique(nodes, pos, 0.5 * pitch_px)
        hit = owner >= 0
        if hit.sum() < 8:
            break
        nodes = apply_homography(dlt(plane[hit], pos[owner[hit]]), plane)
    owner = nearest_unique(nodes, pos, 0.5 * pitch_px)
    grid = np.full((n_rows * n_cols, 2), np.nan)
    grid[owner >= 0] = pos[owner[owner >= 0]]
    nodes = nodes.reshape(n_rows, n_cols, 2)
    grid = grid.reshape(n_rows, n_cols, 2)
    grid = apply_corrections(grid, corrections, forced_positions, nodes, pitch_px)
    return GridAssignment(grid, np.isfinite(grid).all(-1), nodes)


def _apparent_strain(
    view: Callable[[np.ndarray], np.ndarray],
    read: Callable[[np.ndarray], np.ndarray],
    q: np.ndarray,
    shift_mm: float = 1.0,
) -> float:
    """Largest mean strain a rigid shift of the sample shows when measured wrongly.

    The nodes ``q`` (plane mm) are imaged by ``view`` (plane -> px), shifted by
    ``shift_mm`` along y and then x, and read back by ``read`` (px -> plane); the strain
    is the symmetric part of the affine map between the two readings minus identity. A
    tilt shows in proportion to the shift; a lens mostly to its square (the curvature of
    its scale does not average out over the grid), so a slope alone would miss it.
    """
    before = read(view(q))
    design = np.column_stack([before, np.ones(len(q))])
    worst = 0.0
    for shift in np.eye(2) * shift_mm:
        a = np.linalg.lstsq(design, read(view(q + shift)), rcond=None)[0][:2].T
        worst = max(worst, float(np.abs(0.5 * (a + a.T) - np.eye(2)).max()))
    return worst


def _rel_std(d: np.ndarray) -> float:
    d = d[np.isfinite(d)]
    return float(np.std(d) / np.mean(d)) if len(d) > 1 else float("nan")


def quality_report(
    grid_positions: np.ndarray,
    pitch_mm: float,
    image_shape: tuple,
    distortion: Distortion | None = None,
    homography_corrected: bool = False,
    focal_px: float | None = None,
) -> dict:
    """How far the first frame's view is from the method's assumptions.

    Parameters
    ----------
    grid_positions : ndarray (R, C, 2)
        First-frame dot centres (row, col) px, NaN where missing.
    pitch_mm : float
        Printed grid pitch in mm.
    image_shape : tuple
        Frame shape (rows, cols): the lens centre and the corners the distortion is
        reported at.
    distortion : Distortion, optional
        A lens correction that will be applied; without one, a k1-only lens is fitted
        here to report its size (nothing is corrected).
    homography_corrected : bool
        Whether mm coordinates come from the homography (no tilt warning then).
    focal_px : float, optional
        Known focal length for the tilt; estimated from the view otherwise.

    Returns
    -------
    dict
        JSON-ready: ``residual_px`` / ``residual_max_px`` (grid fit after the given
        correction), ``residual_raw_px`` (homography alone), ``residual_lens_px`` (after
        the given or the k1-only lens), ``tilt_deg`` (``about_x``, ``about_y``,
        ``total``), ``focal_px``, ``focal_estimated``, ``distortion_px`` (largest lens
        shift in the image, at a corner), ``distortion_estimated``, ``pitch_uniformity``
        (relative std of the local spacing in the plane), ``image_pitch_variation`` (the
        same in the image), ``scale_gradient_per_mm`` (largest mean strain that a rigid
        1 mm shift of the sample shows under a single scale), ``lens_gradient_per_mm``
        (the same from the lens, under the homography alone), ``missing_nodes``,
        ``empty_rows`` / ``empty_cols``, ``incomplete_rows`` / ``incomplete_cols`` and
        ``warnings`` (strings).
    """
    g = np.asarray(grid_positions, dtype=float)
    raw = fit_homography(g, pitch_mm, image_shape)
    lens = distortion or estimate_distortion(g, pitch_mm, image_shape, ("k1",))
    pts = lens.undistort(g) if distortion is not None else g
    valid = np.isfinite(g).all(-1)
    hom = lens.homography if distortion is not None else raw
    tilt = hom.tilt_deg(focal_px)
    plane = hom.to_plane(pts)
    spacing = [
        np.linalg.norm(np.diff(a, axis=ax), axis=-1).ravel() for a in (plane, g) for ax in (0, 1)
    ]
    res = np.linalg.norm(hom.residuals[hom.inliers], axis=-1)
    # What a 1 mm rigid motion shows as: under one scale (px read as they are, the scale
    # cancels in a strain), and under the homography alone through the lens.
    q = nodes_mm(g.shape[:2], pitch_mm)[valid]
    gradient = _apparent_strain(hom.to_image, lambda p: p, q)
    lens_view = lens.homography.to_image
    lens_gradient = _apparent_strain(lambda x: lens.distort(lens_view(x)), raw.to_plane, q)
    report = {
        "residual_px": hom.residual_px,
        "residual_max_px": float(res.max()),
        "residual_raw_px": raw.residual_px,
        "tilt_deg": {"about_x": tilt.about_x, "about_y": tilt.about_y, "total": tilt.total},
        "focal_px": tilt.focal_px,
        "focal_estimated": tilt.focal_estimated,
        "distortion_px": lens.max_shift_px(image_shape),
        "residual_lens_px": lens.homography.residual_px,
        "distortion_estimated": distortion is None,
        "pitch_uniformity": _rel_std(np.concatenate(spacing[:2])),
        "image_pitch_variation": _rel_std(np.concatenate(spacing[2:])),
        "scale_gradient_per_mm": gradient,
        "lens_gradient_per_mm": lens_gradient,
        "missing_nodes": int((~valid).sum()),
        "empty_rows": [int(i) for i in np.flatnonzero(~valid.any(1))],
        "empty_cols": [int(i) for i in np.flatnonzero(~valid.any(0))],
        "incomplete_rows": [int(i) for i in np.flatnonzero(~valid.all(1))],
        "incomplete_cols": [int(i) for i in np.flatnonzero(~valid.all(0))],
    }
    warn = []
    if tilt.total > TILT_LIMIT_DEG and not homography_corrected:
        warn.append(
            f"the optical axis is {tilt.total:.1f} deg from the sample normal (limit "
            f"{TILT_LIMIT_DEG:g}): with one scale (eq. 4) a 1 mm motion of the sample shows as "
            f"~{gradient * 1e6:.0f} microstrain; map markers with the grid homography"
        )
    if distortion is None and lens_gradient > GRADIENT_LIMIT:
        warn.append(
            f"the grid departs from a projective square grid by {raw.residual_px:.3f} px RMS: "
            f"lens distortion (~{report['distortion_px']:.1f} px at the image corner, "
            f"a 1 mm motion shows as ~{lens_gradient * 1e6:.0f} microstrain) or a sample "
            "that is not flat; correct the lens with estimate_distortion"
        )
    elif hom.residual_px > RESIDUAL_LIMIT_PX:
        after = "after the lens correction " if distortion is not None else ""
        warn.append(
            f"{after}the grid departs from a square grid by {hom.residual_px:.2f} px RMS "
            f"(a lens fit leaves {lens.homography.residual_px:.2f}): the sample is not flat, "
            "the print is uneven or dot centres are disturbed (fibres, dirt)"
        )
    if report["pitch_uniformity"] > PITCH_LIMIT:
        warn.append(
            f"uneven pitch in the sample plane ({report['pitch_uniformity']:.1%} relative std "
            "of the local spacing): the print, a bent sample or uncorrected distortion"
        )
    if n_missing := report["missing_nodes"]:
        dots = "1 grid dot is" if n_missing == 1 else f"{n_missing} grid dots are"
        warn.append(
            f"{dots} missing (rows "
            f"{report['incomplete_rows']}, columns {report['incomplete_cols']}); strains next "
            "to them are lost and a missing edge row shifts the grid fit"
        )
    report["warnings"] = warn
    return report
