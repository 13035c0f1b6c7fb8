"""Synthetic reference plates: a printed chessboard on a rigid plate, rendered exactly.

Section 2.5 of the paper photographs two rigid plates with a printed chessboard beside the
sample, one fixed to the still jaw and one to the moving jaw. This module draws such a
plate into a frame rendered by :func:`~.synth.render_frame`, with the true positions of
its inner corners.

A chessboard is a product of two square waves, ``s(y) s(x)`` in the board's own axes, and
the board, its white margin and the plate are products of two box functions. A similarity
maps the board's axes to two orthogonal image directions, in which an isotropic Gaussian
lens blur is separable too, so the blurred scene is a sum of products of 1-D sums of
``erf`` steps, evaluated in closed form. Pixel integration is a symmetric Gauss-Legendre
rule over the square pixel. Every step is point-symmetric about every inner corner, so a
corner's true position is the image of the board corner with no approximation at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtr

from napari_paperstrain.engine.synth._paper import Motion, PaperSpec

if TYPE_CHECKING:
    from skimage.transform import ProjectiveTransform

__all__ = [
    "PlateSpec",
    "RigSequence",
    "motion_matrix",
    "plate_corners",
    "render_plate",
    "rig_sequence",
]


@dataclass(frozen=True)
class PlateSpec:
    """A chessboard plate as it appears in frame 0 (lengths in px of frame 0).

    ``pattern`` counts inner corners (n_rows, n_cols); the board has one more square each
    way, its top-left square is black, and it is printed on a white plate reaching
    ``margin_squares`` squares beyond the board on every side.

    Attributes
    ----------
    pattern : (int, int)
        Inner corners (n_rows, n_cols).
    square_px : float
        Side of a square, px.
    centre : (float, float)
        The board's centre (row, col) px in frame 0.
    angle_deg : float
        The board's turn in the image, degrees.
    margin_squares : float
        How far the white plate reaches beyond the board, in squares.
    white, black : float
        Grey levels of the plate and of the black squares.
    blur_px : float
        Gaussian optical blur (sigma), px.
    """

    pattern: tuple[int, int] = (5, 7)
    square_px: float = 16.0
    centre: tuple[float, float] = (100.0, 100.0)
    angle_deg: float = 0.0
    margin_squares: float = 0.6
    white: float = 0.92
    black: float = 0.08
    blur_px: float = 0.9

    @property
    def board_size_px(self) -> tuple[float, float]:
        """Height and width of the printed board (all its squares), px."""
        return ((self.pattern[0] + 1) * self.square_px, (self.pattern[1] + 1) * self.square_px)


def motion_matrix(motion: Motion, centre: np.ndarray) -> np.ndarray:
    """The 3x3 homogeneous (row, col) matrix of ``motion`` about ``centre``.

    :class:`~.synth.Motion` moves ``X`` to ``A (X - centre) + centre + offset``; plates
    and sample must share the centre for a camera motion to move them as one scene.

    Parameters
    ----------
    motion : Motion
        The motion.
    centre : ndarray of shape (2,)
        Its centre (row, col) px.

    Returns
    -------
    ndarray of shape (3, 3)
        ``[[A, centre - A centre + offset], [0, 0, 1]]``.
    """
    a = np.asarray(motion.matrix, dtype=float)
    c = np.asarray(centre, dtype=float)
    h = np.eye(3)
    h[:2, :2] = a
    h[:2, 2] = c - a @ c + np.asarray(motion.offset, dtype=float)
    return h


def _board_axes(spec: PlateSpec) -> np.ndarray:
    """Frame-0 (row, col) directions of the board's row and column axes (as columns)."""
    a = np.deg2rad(spec.angle_deg)
    # Same sense as synth.grid_centres: a positive angle turns the board counter-clockwise.
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _as_matrix(transform: ProjectiveTransform | ArrayLike | None) -> np.ndarray:
    if transform is None:
        return np.eye(3)
    m = np.asarray(getattr(transform, "params", transform), dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"a plate transform is a 3x3 homogeneous matrix, got shape {m.shape}")
    return m


def plate_corners(
    spec: PlateSpec, transform: ProjectiveTransform | ArrayLike | None = None
) -> np.ndarray:
    """True inner-corner positions (n_rows, n_cols, 2) (row, col) after ``transform``.

    ``transform`` is a 3x3 homogeneous (row, col) matrix (or anything with such a
    ``.params``), applied to frame-0 image coordinates; identity when omitted.

    Parameters
    ----------
    spec : PlateSpec
        The plate in frame 0.
    transform : transform or ndarray of shape (3, 3), optional
        The motion applied, (row, col) homogeneous.

    Returns
    -------
    ndarray of shape (n_rows, n_cols, 2)
        The corners (row, col) px.
    """
    n_rows, n_cols = spec.pattern
    a = spec.square_px
    y = (np.arange(n_rows) - (n_rows - 1) / 2) * a
    x = (np.arange(n_cols) - (n_cols - 1) / 2) * a
    yy, xx = np.meshgrid(y, x, indexing="ij")
    local = np.stack([yy, xx], axis=-1) @ _board_axes(spec).T + np.asarray(spec.centre)
    m = _as_matrix(transform)
    return local @ m[:2, :2].T + m[:2, 2]


def _box(t: np.ndarray, half: float, sigma: float) -> np.ndarray:
    return ndtr((t + half) / sigma) - ndtr((t - half) / sigma)


def _square_wave(t: np.ndarray, n_squares: int, a: float, sigma: float) -> np.ndarray:
    """Blurred ``+1, -1, +1, ...`` over ``n_squares`` squares of side ``a`` centred on 0."""
    edges = (np.arange(n_squares + 1) - n_squares / 2) * a
    signs = (-1.0) ** np.arange(n_squares)
    heights = np.diff(np.concatenate([[0.0], signs, [0.0]]))
    if sigma > a / 8:
        return sum(h * ndtr((t - e) / sigma) for e, h in zip(edges, heights, strict=True))
    # Steps further than 1.5 squares away are saturated (erf tail < 1e-40): sum the
    # three nearest exactly and take the level the others have reached.
    k = np.clip(np.rint((t - edges[0]) / a).astype(int), 0, n_squares)
    level = np.concatenate([[0.0], np.cumsum(heights)])  # value left of edge k
    out = np.zeros_like(t)
    for j in (-1, 0, 1):
        kj = np.clip(k + j, 0, n_squares)
        valid = (k + j >= 0) & (k + j <= n_squares)
        out += np.where(valid, heights[kj] * ndtr((t - edges[kj]) / sigma), 0.0)
    return out + level[np.clip(k - 1, 0, n_squares + 1)] * (k >= 1)


def render_plate(
    image: np.ndarray,
    spec: PlateSpec,
    transform: ProjectiveTransform | ArrayLike | None = None,
    quadrature: int = 4,
) -> np.ndarray:
    """Draw the plate moved by ``transform`` into ``image`` (in place); return its corners.

    Parameters
    ----------
    image : ndarray (M, N), float
        A rendered frame; the opaque plate hides what it covers.
    spec : PlateSpec
        The plate in frame 0.
    transform : (3, 3) array-like or skimage transform, optional
        A similarity of (row, col) image coordinates from frame 0 to this frame (camera
        motion, jaw motion, or both composed); identity when omitted.
    quadrature : int
        Gauss-Legendre points per pixel side for the pixel integration.

    Returns
    -------
    corners : ndarray (n_rows, n_cols, 2)
        True inner-corner positions (row, col) in this frame.
    """
    m = _as_matrix(transform)
    lin = m[:2, :2]
    scale = np.sqrt(abs(np.linalg.det(lin)))
    if not np.allclose(lin.T @ lin, scale**2 * np.eye(2), atol=1e-9 * max(scale**2, 1.0)):
        raise ValueError("render_plate needs a similarity (rotation, scale, translation)")
    # Board coordinates of an image point: undo the motion, then the board's pose.
    to_board = _board_axes(spec).T @ np.linalg.inv(lin)
    origin = np.asarray(spec.centre, dtype=float)
    sigma = spec.blur_px / scale  # the lens blur, measured in frame-0 board px
    a = spec.square_px
    n_rows, n_cols = spec.pattern
    h_board, w_board = spec.board_size_px
    half_plate = 0.5 * np.array([h_board, w_board]) + spec.margin_squares * a

    corners_board = np.array([[sy, sx] for sy in (-1, 1) for sx in (-1, 1)]) * half_plate
    shift = m[:2, 2] + lin @ origin  # the image of the plate centre
    extent = corners_board @ np.linalg.inv(to_board).T + shift
    lo = np.floor(extent.min(axis=0) - 5 * spec.blur_px - 2).astype(int)
    hi = np.ceil(extent.max(axis=0) + 5 * spec.blur_px + 2).astype(int)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array(image.shape) - 1)
    if np.any(hi < lo):
        return plate_corners(spec, m)

    nodes, weights = np.polynomial.legendre.leggauss(quadrature)
    nodes, weights = 0.5 * nodes, 0.5 * weights
    rows = np.arange(lo[0], hi[0] + 1, dtype=float)
    cols = np.arange(lo[1], hi[1] + 1, dtype=float)
    cover = np.zeros((len(rows), len(cols)))
    paint = np.zeros((len(rows), len(cols)))
    for dy, wy in zip(nodes, weights, strict=True):
        for dx, wx in zip(nodes, weights, strict=True):
            pr = rows[:, None] + dy - shift[0]
            pc = cols[None, :] + dx - shift[1]
            # Board coordinates (y along the board's rows, x along its columns).
            by = to_board[0, 0] * pr + to_board[0, 1] * pc
            bx = to_board[1, 0] * pr + to_board[1, 1] * pc
            plate = _box(by, half_plate[0], sigma) * _box(bx, half_plate[1], sigma)
            board = _box(by, 0.5 * h_board, sigma) * _box(bx, 0.5 * w_board, sigma)
            checks = _square_wave(by, n_rows + 1, a, sigma) * _square_wave(
                bx, n_cols + 1, a, sigma
            )
            # Top-left square black: black where board and checks agree (+1 * +1).
            dark = 0.5 * (board + checks)
            w = wy * wx
            cover += w * plate
            paint += w * (spec.white * plate - (spec.white - spec.black) * dark)
    window = image[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1]
    window[...] = window * (1.0 - cover) + paint
    return plate_corners(spec, m)


@dataclass
class RigSequence:
    """A generated tensile test photographed with two plates by a drifting camera.

    ``corners`` are the sample's ROI corner dots in frame 0; regions are the plates' boxes
    (r0, c0, r1, c1) in frame 0; ``camera`` the camera's (3, 3) (row, col) motion per frame;
    ``jaw_mm`` the moving jaw's true travel away from the sample (mm).

    Attributes
    ----------
    frames : list of ndarray
        Grey frames, float32 in [0, 1].
    corners : ndarray of shape (4, 2)
        The sample's ROI corner dots in frame 0 (row, col) px.
    spec : PaperSpec
        The sample's paper and its view.
    true_strain_y, true_strain_x : ndarray of shape (F,)
        The sample's true strains along and across the tensile direction.
    fixed, moving : PlateSpec
        The plates on the still jaw (below) and on the moving jaw (above).
    fixed_region, moving_region : (float, float, float, float)
        Each plate's box (r0, c0, r1, c1) in frame 0, the board grown by 6 px.
    fixed_corners, moving_corners : ndarray of shape (F, R, C, 2)
        True inner corners of each plate per frame, (row, col) px.
    camera : ndarray of shape (F, 3, 3)
        The camera's (row, col) motion per frame, homogeneous.
    jaw_mm : ndarray of shape (F,)
        The moving jaw's true travel away from the sample, mm.
    """

    frames: list[np.ndarray]
    corners: np.ndarray
    spec: PaperSpec
    true_strain_y: np.ndarray
    true_strain_x: np.ndarray
    fixed: PlateSpec
    moving: PlateSpec
    fixed_region: tuple[float, float, float, float]
    moving_region: tuple[float, float, float, float]
    fixed_corners: np.ndarray
    moving_corners: np.ndarray
    camera: np.ndarray
    jaw_mm: np.ndarray


def _region(spec: PlateSpec, margin: float) -> tuple[float, float, float, float]:
    """The board's bounding box in frame 0 grown by ``margin`` px: (r0, c0, r1, c1)."""
    h, w = spec.board_size_px
    box = np.array([[sy * h, sx * w] for sy in (-0.5, 0.5) for sx in (-0.5, 0.5)])
    pts = box @ _board_axes(spec).T + np.asarray(spec.centre)
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def rig_sequence(
    strains: np.ndarray,
    camera_shift_px: tuple[float, float] = (2.3, -1.7),
    camera_rotation_deg: float = 0.8,
    poisson: float = 0.3,
    spec: PaperSpec | None = None,
    seed: int = 3,
) -> RigSequence:
    """Render a tensile test between a fixed (below) and a moving (above) plate.

    The sample strains uniformly between the clamps, just outside its top and bottom dot
    rows: ``strains`` along the rows, ``-poisson`` times that across. The moving plate
    travels with the top clamp. The camera drifts linearly to ``camera_shift_px`` and
    turns to ``camera_rotation_deg`` (about the image centre) over the sequence, moving
    sample and both plates alike.

    Parameters
    ----------
    strains : ndarray of shape (F,)
        The sample's strain per frame along the tensile direction.
    camera_shift_px : (float, float), optional
        The camera's drift (row, col) px by the last frame.
    camera_rotation_deg : float, optional
        The camera's turn by the last frame, degrees.
    poisson : float, optional
        The sample's Poisson's ratio.
    spec : PaperSpec, optional
        The sample's paper; a 340 x 240 px view of 7 x 8 dots at 18 px/mm by default.
    seed : int, optional
        Seed of the default paper.

    Returns
    -------
    RigSequence
        The frames with the truth of the sample, the plates, the camera and the jaw.
    """
    from napari_paperstrain.engine.synth._paper import (
        Motion,
        draw_scene,
        grid_centres,
        image_centre,
        render_frame,
    )

    spec = spec or PaperSpec(shape=(340, 240), res_px_per_mm=18.0, n_rows=7, n_cols=8,
                             texture=0.01, seed=seed)  # fmt: skip
    centre = image_centre(spec)
    half_h = 0.5 * (spec.n_rows - 1) * spec.pitch_px
    clamp_fixed, clamp_moving = centre[0] + half_h + 0.5 * spec.pitch_px, centre[0] - half_h
    clamp_moving -= 0.5 * spec.pitch_px
    gap = 3.5 * spec.pitch_px  # from the outer dot rows to the plates' centres
    moving = PlateSpec(pattern=(3, 7), square_px=12.0, centre=(centre[0] - half_h - gap, 123.1))
    fixed = PlateSpec(pattern=(3, 7), square_px=12.0, centre=(centre[0] + half_h + gap, 117.6))
    scene = draw_scene(spec)
    eps = np.asarray(strains, dtype=float)
    frames, fixed_c, moving_c, cams = [], [], [], []
    for i, (e, f) in enumerate(zip(eps, np.linspace(0.0, 1.0, len(eps)), strict=True)):
        a = np.deg2rad(f * camera_rotation_deg)
        cam = Motion(np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]),
                     f * np.asarray(camera_shift_px, dtype=float))  # fmt: skip
        # Material at row Y moves by e (Y - clamp_fixed): the fixed clamp stays still.
        sample = Motion(
            np.diag([1 + e, 1 - poisson * e]), np.array([e * (centre[0] - clamp_fixed), 0])
        )
        seen = Motion(cam.matrix @ sample.matrix, cam.matrix @ sample.offset + cam.offset)
        image = render_frame(spec, seen, i, scene).astype(float)
        c = motion_matrix(cam, centre)
        jaw = np.eye(3)
        jaw[0, 2] = e * (clamp_moving - clamp_fixed)
        fixed_c.append(render_plate(image, fixed, c))
        moving_c.append(render_plate(image, moving, c @ jaw))
        frames.append(image.astype(np.float32))
        cams.append(c)
    g0 = grid_centres(spec)
    corners = np.array([g0[0, 0], g0[0, -1], g0[-1, -1], g0[-1, 0]])
    jaw_mm = eps * (clamp_fixed - clamp_moving) / spec.res_px_per_mm
    return RigSequence(frames, corners, spec, eps, -poisson * eps, fixed, moving,
                       _region(fixed, 6.0), _region(moving, 6.0), np.array(fixed_c),
                       np.array(moving_c), np.array(cams), jaw_mm)  # fmt: skip
