"""Perspective bias of dot centres: the image of a circle's centre is not its ellipse's centre.

Under a homography a printed circle images exactly as an ellipse (a conic maps to a
conic), but the ellipse's centre, which any symmetric centre estimator finds
(:func:`~.detect.refine_subpixel`, or OpenCV's blob moments), is not the image of the
circle's centre: the near half of the dot is magnified more than the far half. The
difference grows with the dot's radius squared and with the tilt (Heikkilä, 2000). It is
computed here in closed form from the conic, and removed by alternating a homography fit
with the correction of the measured centres.

Coordinates are (row, col) px in the image and (y, x) mm in the sample plane.

References
----------
J. Heikkilä, "Geometric camera calibration using circular control points", IEEE Trans.
Pattern Anal. Mach. Intell. 22 (2000) 1066-1077.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from napari_paperstrain.engine.geometry._distortion import Distortion, estimate_distortion
from napari_paperstrain.engine.geometry._homography import (
    GridHomography,
    apply_homography,
    fit_homography,
    nodes_mm,
)

__all__ = ["BiasCorrection", "correct_perspective_bias", "ellipse_centres", "perspective_bias"]


def ellipse_centres(matrix: np.ndarray, centres_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Image centres of the ellipses that printed circles become under a homography.

    Parameters
    ----------
    matrix : ndarray (3, 3)
        Homography from the plane (y, x, 1) mm to the image (row, col, 1) px.
    centres_mm : ndarray (..., 2)
        Circle centres (y, x) mm in the plane.
    radius_mm : float
        Printed circle radius, mm.

    Returns
    -------
    ndarray (..., 2)
        Centre (row, col) px of each image ellipse; NaN where the centre is NaN.

    Notes
    -----
    The circle ``|q - c|^2 = r^2`` is the conic ``Q = [[I, -c], [-c^T, |c|^2 - r^2]]``;
    its image is ``A = H^-T Q H^-1`` and the centre of a conic ``A`` solves
    ``A[:2, :2] p = -A[:2, 2]``.
    """
    c = np.asarray(centres_mm, dtype=float)
    flat = c.reshape(-1, 2)
    n = len(flat)
    q = np.zeros((n, 3, 3))
    q[:, 0, 0] = q[:, 1, 1] = 1.0
    q[:, :2, 2] = q[:, 2, :2] = -flat
    q[:, 2, 2] = np.sum(flat**2, axis=1) - float(radius_mm) ** 2
    inv = np.linalg.inv(np.asarray(matrix, dtype=float))
    a = inv.T @ q @ inv
    ok = np.isfinite(flat).all(axis=1)
    out = np.full((n, 2), np.nan)
    if ok.any():
        out[ok] = np.linalg.solve(a[ok, :2, :2], -a[ok, :2, 2, None])[..., 0]
    return out.reshape(c.shape)


def perspective_bias(matrix: np.ndarray, centres_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Ellipse centre minus projected circle centre, px, for each circle (..., 2).

    What a centre estimator that finds the ellipse's centre measures beyond where the
    homography ``matrix`` (plane mm to image px) puts the circle's centre; see
    :func:`ellipse_centres`. Zero for a fronto-parallel view or an affine ``matrix``.

    Parameters
    ----------
    matrix : ndarray of shape (3, 3)
        Homography from the sample plane (mm) to the image (px).
    centres_mm : ndarray of shape (..., 2)
        The printed circles' centres in the plane, mm.
    radius_mm : float
        The printed circles' radius, mm.

    Returns
    -------
    ndarray of shape (..., 2)
        The bias (row, col) px per circle.
    """
    c = np.asarray(centres_mm, dtype=float)
    return ellipse_centres(matrix, c, radius_mm) - apply_homography(np.asarray(matrix, float), c)


@dataclass(frozen=True, eq=False)
class BiasCorrection:
    """A grid fit with the perspective bias of its dot centres removed.

    Attributes
    ----------
    positions : ndarray (R, C, 2)
        Measured centres minus the bias: the images of the circles' centres (observed
        px, i.e. still distorted by the lens when there is one).
    bias : ndarray (R, C, 2)
        The bias removed, px.
    homography : GridHomography
        Fitted to the corrected centres (after the lens correction, with a lens).
    lens : Distortion or None
        The lens fitted jointly, with ``lens_distortion=True``.
    residual_before_px : float
        RMS residual of the same fit on the uncorrected centres.
    iterations : int
        Fit and correct rounds until the bias changed by less than ``tol_px``.
    """

    positions: np.ndarray
    bias: np.ndarray
    homography: GridHomography
    lens: Distortion | None
    residual_before_px: float
    iterations: int

    @property
    def residual_px(self) -> float:
        """RMS residual of the fit on the corrected centres, px."""
        return self.homography.residual_px


def correct_perspective_bias(
    grid_positions: np.ndarray,
    pitch_mm: float,
    dot_mm: float,
    image_shape: tuple | None = None,
    lens_distortion: bool = False,
    max_iterations: int = 10,
    tol_px: float = 1e-4,
) -> BiasCorrection:
    """Fit the grid, remove each dot's perspective bias, refit, until the bias settles.

    Parameters
    ----------
    grid_positions : ndarray (R, C, 2)
        Measured dot centres (row, col) px, NaN where missing.
    pitch_mm, dot_mm : float
        Printed pitch and dot diameter; node (r, c) is at (r, c) * pitch mm.
    image_shape : tuple, optional
        Frame shape (needed with ``lens_distortion``, and for the tilt).
    lens_distortion : bool
        Fit the lens (:func:`~.geometry.estimate_distortion`) with the homography. The
        bias is computed in the ideal (undistorted) image and subtracted from the
        observed centres: the lens changes it by its own relative scale change over a
        dot, a fraction of a percent of an already small bias.
    max_iterations : int
        Upper bound on fit / correct rounds (each round's bias depends on the fit).
    tol_px : float
        Stop once the bias changes by less than this anywhere, px.

    Returns
    -------
    BiasCorrection
    """
    if not 0 < dot_mm < pitch_mm:
        raise ValueError(f"the dot diameter must be between 0 and the pitch; got {dot_mm:g} mm")
    if lens_distortion and image_shape is None:
        raise ValueError("fitting the lens needs the image shape (its centre and size)")
    g = np.asarray(grid_positions, dtype=float)
    q = nodes_mm(g.shape[:2], pitch_mm)
    radius = 0.5 * float(dot_mm)

    def fit(points: np.ndarray) -> tuple[GridHomography, Distortion | None]:
        if lens_distortion:
            lens = estimate_distortion(points, pitch_mm, image_shape)
            return lens.homography, lens
        return fit_homography(points, pitch_mm, image_shape), None

    hom, lens = fit(g)
    before = hom.residual_px
    bias = np.zeros_like(g)
    rounds = 0
    while rounds < max_iterations:
        rounds += 1
        new = perspective_bias(hom.matrix, q, radius)
        new[~np.isfinite(g).all(axis=-1)] = np.nan
        step = np.nanmax(np.abs(new - bias), initial=0.0)
        bias = new
        hom, lens = fit(g - bias)
        if step < tol_px:
            break
    return BiasCorrection(g - bias, bias, hom, lens, before, rounds)
