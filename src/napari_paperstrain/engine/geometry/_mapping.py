"""The camera geometry of an analysis: how marker pixels become sample-plane millimetres.

With ``Parameters(geometry="scale")`` (the default) the pipeline keeps the paper's single
scale (eq. 4). With ``geometry="projective"`` the first frame's grid fixes a
:class:`PlaneMapping` for the whole sequence: the homography from the image to the
printed square grid (:func:`~.geometry.fit_homography`), after an optional lens
correction of the marker coordinates (:func:`~.geometry.estimate_distortion`, with
``lens_distortion=True``, or a lens calibrated beforehand with
:func:`lens_from_image` on a photograph of a chessboard or a dot grid, recognised by
:func:`calibration_grid`, as ``lens_coefficients``). Node (0, 0) of the first frame is at
(0, 0) mm and the mm axes run along the grid's columns (y) and rows (x), so a camera
that looks at the sample obliquely, or through a distorting lens, still gives the
sample's own strains.

:func:`geometry_report` is the quality report of any analysis, whichever geometry it
used: :func:`~.geometry.quality_report` on the first frame's grid, plus how much the
homography and the lens correction change the mean strains; :func:`grid_quality` is its
first-frame part, before tracking (the GUI's live report).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from napari_paperstrain.engine._errors import PlateError
from napari_paperstrain.engine._params import Parameters
from napari_paperstrain.engine.detect import find_chessboard_corners
from napari_paperstrain.engine.geometry import find_grid
from napari_paperstrain.engine.geometry._distortion import (
    Distortion,
    GridHomography,
    estimate_distortion,
    fit_homography,
    quality_report,
)
from napari_paperstrain.engine.geometry._homography import image_frame
from napari_paperstrain.engine.strain import StrainResult, scale_from_grid

if TYPE_CHECKING:  # the pipeline imports this module
    from napari_paperstrain.engine._analysis import Analysis

__all__ = [
    "CALIBRATION_PATTERNS",
    "PlaneMapping",
    "calibration_grid",
    "fit_mapping",
    "geometry_report",
    "grid_coverage",
    "grid_quality",
    "lens_from_image",
    "plane_strains",
]

#: What :func:`calibration_grid` looks for: either target, or one of them.
CALIBRATION_PATTERNS = ("auto", "chessboard", "dots")
# A chessboard lattice smaller than this is taken for stray saddles: 3 x 4 corners, as
# many as the unknowns of a lens (4) and a homography (8).
_MIN_CORNERS = 12


@dataclass(frozen=True, eq=False)
class PlaneMapping:
    """Image (row, col) px to sample-plane (y, x) mm, fixed by the first frame's grid.

    Attributes
    ----------
    homography : GridHomography
        From lens-corrected px (or observed px without a lens) to the plane.
    lens : Distortion or None
        The lens whose effect is removed from marker coordinates first.
    """

    homography: GridHomography
    lens: Distortion | None = None

    def to_mm(self, positions_px: np.ndarray) -> np.ndarray:
        """Observed (row, col) px of shape (..., 2) to (y, x) mm; NaN stays NaN.

        Parameters
        ----------
        positions_px : ndarray of shape (..., 2)
            Observed marker positions (row, col) px.

        Returns
        -------
        ndarray of shape (..., 2)
            (y, x) mm in the sample plane: the lens undone, then the homography's inverse.
        """
        p = np.asarray(positions_px, dtype=float)
        if self.lens is not None:
            p = self.lens.undistort(p)
        return self.homography.to_plane(p)

    def to_dict(self) -> dict:
        """JSON-ready: the homography (plane mm to image px) and the lens terms.

        Returns
        -------
        dict
            ``homography_mm_to_px`` (3 x 3 nested list) and, with a lens, ``lens`` (its terms,
            ``centre_px`` and scale).
        """
        out: dict = {"homography_mm_to_px": self.homography.matrix.tolist()}
        if self.lens is not None:
            out["lens"] = {
                "k1": self.lens.k1,
                "k2": self.lens.k2,
                "p1": self.lens.p1,
                "p2": self.lens.p2,
                "centre_px": self.lens.centre.tolist(),
                "radius_unit_px": self.lens.scale_px,
            }
        return out


def fit_mapping(
    grid_positions: np.ndarray, params: Parameters, image_shape: tuple | None
) -> PlaneMapping:
    """The mapping of a sequence from its first frame's grid.

    Parameters
    ----------
    grid_positions : ndarray (R, C, 2)
        First-frame dot centres (row, col) px, NaN where missing.
    params : Parameters
        ``pitch_mm``; ``lens_distortion`` fits the lens (k1, k2, p1, p2) jointly with
        the homography, ``lens_coefficients`` takes a calibrated one; neither: no lens.
    image_shape : tuple or None
        Frame shape: the lens centre is the image centre (the points' own centre when
        None, which also leaves the tilt unknown).

    Returns
    -------
    PlaneMapping
        The homography, with the lens when one is fitted or given.

    Raises
    ------
    ValueError
        Fewer than 6 grid dots, or a calibrated lens without ``image_shape``.
    """
    pitch = params.pitch_mm
    if params.lens_coefficients is not None:
        if image_shape is None:
            raise ValueError("a calibrated lens needs the frame shape (its centre and size)")
        centre, scale = image_frame(image_shape, None)
        k = [float(v) for v in params.lens_coefficients]
        lens = Distortion(*k, centre, scale, None, float("nan"))  # homography fitted next
        hom = fit_homography(lens.undistort(grid_positions), pitch, image_shape)
        return PlaneMapping(hom, Distortion(*k, centre, scale, hom, hom.residual_px))
    if params.lens_distortion:
        lens = estimate_distortion(grid_positions, pitch, image_shape)
        return PlaneMapping(lens.homography, lens)
    return PlaneMapping(fit_homography(grid_positions, pitch, image_shape))


def calibration_grid(image: np.ndarray, pattern: str = "auto") -> tuple[np.ndarray, str]:
    """The points of a calibration target in a photograph, and which target it is.

    Parameters
    ----------
    image : ndarray (M, N)
        Grey photograph of a chessboard or of a dot grid.
    pattern : {"auto", "chessboard", "dots"}
        ``"auto"`` looks for both and takes the chessboard when its corners cover at
        least half the area the dot lattice covers. A chessboard's inner corners pass a
        saddle and point-symmetry test that dots fail, so on a dot-grid photograph it
        finds only a few stray corners in some texture (a sweater: 0.1 % of the view,
        where the dots cover 4 to 22 %); the dot search on a chessboard finds a lattice
        of squares or corners too, as large as the board at most (33 % against 36 % on
        OpenCV's 19 x 21 board, 8 to 11 % against 15 to 25 % on its 9 x 6 boards).

    Returns
    -------
    grid : ndarray (R, C, 2)
        Chessboard inner corners (:func:`~.rig.find_chessboard_corners`) or dot
        centres (:func:`~.geometry.find_grid`), (row, col) px, complete.
    kind : {"chessboard", "dots"}

    Raises
    ------
    ValueError
        Neither target was found (or not the one asked for).
    """
    if pattern not in CALIBRATION_PATTERNS:
        raise ValueError(f"unknown calibration pattern {pattern!r}; use {CALIBRATION_PATTERNS}")
    image = np.asarray(image, dtype=float)
    corners = None
    if pattern != "dots":
        corners = _search(find_chessboard_corners, image, PlateError, pattern == "chessboard")
    if pattern == "chessboard":
        return corners, "chessboard"
    dots = _search(lambda im: find_grid(im).positions, image, ValueError, pattern == "dots")
    if corners is not None and corners[..., 0].size >= _MIN_CORNERS:
        area = grid_coverage(corners, image.shape)
        if dots is None or area >= 0.5 * grid_coverage(dots, image.shape):
            return corners, "chessboard"
    if dots is None:
        raise ValueError("neither a chessboard nor a dot grid was found in the image")
    return dots, "dots"


def _search(
    find: Callable[[np.ndarray], np.ndarray],
    image: np.ndarray,
    not_found: type[Exception],
    required: bool,
) -> np.ndarray | None:
    """``find(image)``, or None when it raises ``not_found`` and the target is optional."""
    try:
        return find(image)
    except not_found:
        if required:
            raise
        return None


def grid_coverage(grid_positions: np.ndarray, image_shape: tuple) -> float:
    """Fraction of the image inside the convex hull of a calibration grid's points.

    A lens fitted to one view is determined only where the grid is; beyond it, at the
    image corners, it is extrapolated (a grid covering 2 % of the view can give a lens
    that makes other photographs of the same camera worse).

    Parameters
    ----------
    grid_positions : ndarray of shape (..., 2)
        The grid's points (row, col) px; NaN ones are left out.
    image_shape : tuple
        Shape of the image (rows, cols, ...).

    Returns
    -------
    float
        Hull area over image area, in [0, 1]; 0 for fewer than 3 points or collinear ones.
    """
    p = np.asarray(grid_positions, dtype=float).reshape(-1, 2)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 3:
        return 0.0
    try:
        return float(ConvexHull(p).volume / (image_shape[0] * image_shape[1]))  # 2-D: area
    except QhullError:  # collinear points enclose nothing
        return 0.0


def lens_from_image(image: np.ndarray, pitch_mm: float = 1.0, pattern: str = "auto") -> Distortion:
    """Calibrate the lens on a photograph of a chessboard or a dot grid.

    For ``Parameters.lens_coefficients``. The target is found with no input
    (:func:`calibration_grid`) and the lens fitted jointly with its homography
    (:func:`~.geometry.estimate_distortion`); ``pitch_mm`` (the dot pitch or the square
    side) only scales the homography, not the lens. One view constrains the lens only
    where the target is (:func:`grid_coverage`): photograph one that fills the view, with
    the camera at the focus and zoom of the test.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey photograph of the target, at the size of the test's frames.
    pitch_mm : float, optional
        Dot pitch or chessboard square of the target, mm.
    pattern : str, optional
        One of :data:`CALIBRATION_PATTERNS`: the kind of target, or ``"auto"`` to
        recognise it.

    Returns
    -------
    Distortion
        The lens; its ``coefficients`` go to ``Parameters.lens_coefficients``.

    Raises
    ------
    ValueError
        No target found in the image.
    """
    image = np.asarray(image, dtype=float)
    grid, _ = calibration_grid(image, pattern)
    return estimate_distortion(grid, pitch_mm, image.shape)


def plane_strains(positions_px: np.ndarray, mapping: PlaneMapping, m: int) -> StrainResult:
    """Eqs. 5 to 8 on the plane coordinates of every frame (the projective geometry).

    Parameters
    ----------
    positions_px : ndarray of shape (F, R, C, 2)
        Tracked dot centres (row, col) px; NaN where a marker is invalid.
    mapping : PlaneMapping
        The first frame's pixel-to-plane mapping (:func:`fit_mapping`), lens included.
    m : int
        Half-base in pitches (base ``2 m``).

    Returns
    -------
    StrainResult
        As :meth:`~.strain.StrainResult.compute`, with ``positions_mm`` the plane (y, x)
        mm from grid node (0, 0) instead of one scale from the ROI corner.
    """
    # The mapping already gives mm from node (0, 0): unit scale, zero origin.
    return StrainResult.compute(mapping.to_mm(positions_px), 1.0, np.zeros(2), m)


def grid_quality(grid_positions: np.ndarray, params: Parameters, image_shape: tuple) -> dict:
    """The quality report of a first-frame grid under ``params``' geometry, before tracking.

    The first-frame part of :func:`geometry_report`: :func:`~.geometry.quality_report`
    with the lens that ``params`` asks for (fitted to this grid, or the calibrated one)
    and no tilt warning when the homography maps the markers. For a live view of the
    set-up (the GUI), where there are no strains yet.

    Parameters
    ----------
    grid_positions : ndarray of shape (R, C, 2)
        First-frame dot centres (row, col) px, NaN where missing.
    params : Parameters
        ``geometry``, ``pitch_mm``, ``lens_distortion`` and ``lens_coefficients``.
    image_shape : tuple
        Shape of the first frame.

    Returns
    -------
    dict
        The keys of :func:`~.geometry.quality_report` (``residual_px``, ``tilt_deg``,
        ``distortion_px``, ``warnings``, ...).

    Raises
    ------
    ValueError
        Fewer than 6 grid dots, or a calibrated lens without ``image_shape``.
    """
    projective = params.geometry == "projective"
    lens = fit_mapping(grid_positions, params, image_shape).lens if projective else None
    return quality_report(
        grid_positions, params.pitch_mm, image_shape, lens, homography_corrected=projective
    )


def _max_change(a: StrainResult, b: StrainResult) -> float:
    diff = np.concatenate([a.mean_x - b.mean_x, a.mean_y - b.mean_y])
    diff = diff[np.isfinite(diff)]
    return float(np.abs(diff).max()) if len(diff) else 0.0


def geometry_report(analysis: Analysis) -> dict:
    """The quality report of an analysis, JSON-ready, for either geometry.

    Parameters
    ----------
    analysis : Analysis
        The analysis of a sequence (any geometry).

    Returns
    -------
    dict
        ``geometry``, ``lens_distortion`` and ``lens_calibrated`` (what was used), every
        key of :func:`~.geometry.quality_report` on the first frame's grid
        (``residual_px``, ``tilt_deg``, ``distortion_px``, ``warnings``, ...), the mapping used
        (``mapping``, projective only) and ``strain_change``: the largest change of a
        mean strain over the frames (fractions) that the homography makes against the
        single scale (``projective_vs_scale``), and that the lens correction makes on
        top of the homography (``lens``, when one was fitted or given).
    """
    a, p = analysis, analysis.params
    grid = a.positions[0]
    shape = a.first.image_shape
    mapping = a.mapping
    lens = mapping.lens if mapping is not None else None
    report = {
        "geometry": p.geometry,
        "lens_distortion": p.lens_distortion,
        "lens_calibrated": p.lens_coefficients is not None,
    }
    report.update(
        quality_report(grid, p.pitch_mm, shape, lens, homography_corrected=mapping is not None)
    )
    single = StrainResult.compute(a.positions, a.scale_px_per_mm, a.first.corners[0], p.base_m)
    no_lens = replace(p, lens_distortion=False, lens_coefficients=None, geometry="projective")
    homography_only = plane_strains(a.positions, fit_mapping(grid, no_lens, shape), p.base_m)
    change = {"projective_vs_scale": _max_change(homography_only, single)}
    if lens is not None:
        change["lens"] = _max_change(a.strain, homography_only)
    report["strain_change"] = change
    if mapping is not None:
        report["mapping"] = mapping.to_dict()
    if (note := _scale_mismatch(a)) is not None:
        report["warnings"].append(note)
    return report


#: A given RES this far from the grid's own scale is a wrong RES or a wrong pitch.
SCALE_MISMATCH = 0.02


def _scale_mismatch(a: Analysis) -> str | None:
    """A warning when the RES given disagrees with the grid's spacing at the given pitch.

    Millimetres and displacements use the RES given (strains do not depend on it), so a
    RES of another camera set-up, or a grid printed at another pitch, scales them all.
    """
    given = a.params.res_px_per_mm
    if given is None:
        return None
    try:
        grid = scale_from_grid(a.positions[0], a.params.pitch_mm)
    except ValueError:
        return None
    if abs(given / grid - 1.0) <= SCALE_MISMATCH:
        return None
    return (
        f"the RES given, {given:g} px/mm, is {given / grid:.2f} times what the grid's "
        f"spacing gives at the {a.params.pitch_mm:g} mm pitch ({grid:.3f} px/mm): "
        "millimetres and displacements use the RES given; check it and the pitch"
    )
