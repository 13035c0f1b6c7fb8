"""A chessboard calibration photograph through :mod:`._camera`'s camera, with its truth.

The board lies in the sample plane of :func:`~.synth.camera_map`. Each pixel is
traced back to the plane (lens undone, ray intersected with the plane) at 4 x 4 points
and the Gaussian-blurred board evaluated there exactly: ``sign(u) sign(v)`` blurred is
the product of two blurred signs, ``erf`` of the distance to the nearest line. A
hard-edged board sampled on a sub-grid would instead move edges that run along the
pixel grid by up to half a sub-pixel, and its corners with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from napari_paperstrain.engine.synth._camera import Camera, camera_map
from napari_paperstrain.engine.synth._paper import PaperSpec, image_centre

__all__ = ["ChessboardPhoto", "render_chessboard"]


@dataclass(frozen=True, eq=False)
class ChessboardPhoto:
    """A rendered chessboard and where its inner corners are.

    Attributes
    ----------
    image : ndarray (M, N), float32 in [0, 1]
    corners : ndarray (R - 1, C - 1, 2)
        True image (row, col) px of the inner corners, row 0 at the top.
    """

    image: np.ndarray
    corners: np.ndarray


def _to_plane(spec: PaperSpec, camera: Camera, points: np.ndarray) -> np.ndarray:
    """Image (row, col) px (K, 2) to the flat view's px: the inverse of ``camera_map``."""
    f = camera.focal(spec.shape)
    pp = (np.asarray(spec.shape, float) - 1) / 2
    half_diag = float(np.hypot(*spec.shape) / 2)
    uv = (np.asarray(points, float) - pp)[:, ::-1]  # (x, y) px from the principal point
    if camera.k1:
        ideal = uv.copy()
        for _ in range(100):  # x_d = x (1 + k1 r^2): a fixed point contracting by ~|k1|
            r2 = np.sum((ideal / half_diag) ** 2, axis=1, keepdims=True)
            new = uv / (1 + camera.k1 * r2)
            done = np.abs(new - ideal).max() < 1e-10
            ideal = new
            if done:
                break
        uv = ideal
    centre = image_centre(spec)
    z0 = f / spec.res_px_per_mm
    shift = np.array([*((centre - pp)[::-1] * z0 / f), z0])
    rot = camera.rotation()
    # R (x, y, 0) + t = s (u, v, f); in the plane's frame the third row gives the ray's
    # length s, the first two (x, y).
    rays = np.column_stack([uv, np.full(len(uv), f)]) @ rot  # R^T d, row by row
    t = rot.T @ shift
    xy = (t[2] / rays[:, 2])[:, None] * rays[:, :2] - t[:2]
    return xy[:, ::-1] * spec.res_px_per_mm + centre


def render_chessboard(
    spec: PaperSpec,
    camera: Camera,
    squares: tuple[int, int] = (16, 22),
    square_px: float = 22.0,
    blur_px: float = 0.8,
) -> ChessboardPhoto:
    """A chessboard of ``squares`` centred in the flat view, photographed by ``camera``.

    Parameters
    ----------
    spec : PaperSpec
        Image shape and RES (the flat view's px are 1 / RES mm); dots are not drawn.
    camera : Camera
        Tilt and lens of :func:`~.synth.camera_map`.
    squares : (int, int)
        Squares along the columns and the rows; the inner corners are one fewer.
    square_px : float
        Side of a square in the flat view, px.
    blur_px : float
        Gaussian blur (sigma) in the flat view, px.

    Returns
    -------
    ChessboardPhoto
        The photograph and the true image positions of its inner corners.
    """
    m, n = spec.shape
    ss = 4
    y, x = np.mgrid[0 : m * ss, 0 : n * ss]
    samples = np.stack([(y + 0.5) / ss - 0.5, (x + 0.5) / ss - 0.5], axis=-1).reshape(-1, 2)
    origin = image_centre(spec) - 0.5 * np.asarray(squares, float) * square_px
    board = (_to_plane(spec, camera, samples) - origin) / square_px
    line = np.round(board)
    edge = (-1.0) ** line * special.erf((board - line) * square_px / (np.sqrt(2) * blur_px))
    inside = ((board > 0) & (board < np.asarray(squares))).all(axis=-1)
    value = np.where(inside, 0.5 - 0.4 * edge[:, 0] * edge[:, 1], 0.9)
    image = value.reshape(m, ss, n, ss).mean(axis=(1, 3)).astype(np.float32)
    ij = np.stack(np.mgrid[1 : squares[0], 1 : squares[1]], axis=-1).reshape(-1, 2)
    corners = camera_map(spec, camera)(origin + ij * square_px)
    return ChessboardPhoto(image, corners.reshape(squares[0] - 1, squares[1] - 1, 2))
