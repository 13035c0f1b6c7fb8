"""The tracked markers' final sub-pixel measurement: subset correlation or a paraboloid.

The tracker finds each marker by its dot (the dot template of
:func:`~napari_paperstrain.engine.detect.refine_subpixel`); this module then measures it
(``Parameters.refine``):

``"correlation"`` (default)
    The marker's subset of frame 0 (the dot and the paper around it, 0.8 pitch square)
    matched in the frame by affine IC-GN (:func:`correlate_subsets`), seeded with the
    dot's position and the previous frame's warp. Paper texture, irregular toner and
    fibres across dots are then part of the marker instead of a bias. A match that did
    not converge, correlates below :data:`MIN_ZNCC` or lands more than
    :data:`MAX_SHIFT_RADII` dot radii from the dot keeps the dot's position.
``"dots"``
    The dot template's position as it is.
``"paraboloid"``
    The paper's method: an elliptic paraboloid fitted (least squares) to the dot
    filter's response (eq. 3) on the 3 x 3 pixels around its maximum; the vertex.
"""

from __future__ import annotations

import numpy as np

from napari_paperstrain.engine.detect import filter_at
from napari_paperstrain.engine.track._correlation import (
    GRADIENT_SIGMA,
    correlate_subsets,
    gradient_coefficients,
    spline_coefficients,
    subset_geometry,
)

__all__ = [
    "MAX_SHIFT_RADII",
    "MIN_ZNCC",
    "CorrelationRefiner",
    "refine_paraboloid",
]

#: Below this ZNCC with frame 0 a match is not the marker's (an occlusion, a tear).
MIN_ZNCC = 0.8
#: A match further than this many dot radii from the dot's position is another minimum.
MAX_SHIFT_RADII = 0.5

# Least squares of z = a + b y + c x + d y^2 + e y x + f x^2 on the 3 x 3 neighbourhood.
_YY, _XX = np.mgrid[-1:2, -1:2]
_DESIGN = np.stack(
    [
        np.ones(9),
        _YY.ravel(),
        _XX.ravel(),
        _YY.ravel() ** 2,
        (_YY * _XX).ravel(),
        _XX.ravel() ** 2,
    ],
    axis=1,
)
_FIT = np.linalg.pinv(_DESIGN)


class CorrelationRefiner:
    """Frame 0's subsets and each marker's last warp, for one sequence.

    Parameters
    ----------
    reference : ndarray of shape (M, N)
        Frame 0.
    centres : ndarray of shape (K, 2)
        The markers' frame-0 positions (row, col) px; NaN for nodes not tracked.
    pitch_px : float
        Grid pitch in px (sets the subset, :func:`~.track._correlation.subset_geometry`).
    dot_radius_px : float
        Dot radius in px (the largest accepted distance from the dot's position is
        :data:`MAX_SHIFT_RADII` of it).

    Notes
    -----
    Holds frame 0 and two spline-coefficient arrays of its size (float64): three frames
    of memory for the whole sequence.
    """

    def __init__(
        self, reference: np.ndarray, centres: np.ndarray, pitch_px: float, dot_radius_px: float
    ) -> None:
        self.reference = np.asarray(reference, float)
        self.centres = np.asarray(centres, float).reshape(-1, 2)
        self.half, self.step = subset_geometry(pitch_px)
        self.max_shift = MAX_SHIFT_RADII * dot_radius_px
        self._grad_coef = gradient_coefficients(self.reference, GRADIENT_SIGMA)
        self._raw_coef = spline_coefficients(self.reference)
        self.warps = np.zeros((len(self.centres), 2, 3))
        self.warps[:, 0, 0] = self.warps[:, 1, 1] = 1.0

    def refine(
        self, image: np.ndarray, positions: np.ndarray, valid: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The valid markers measured by correlation with frame 0.

        Parameters
        ----------
        image : ndarray of shape (M, N)
            The frame.
        positions : ndarray of shape (K, 2)
            The dot template's positions in it (row, col) px.
        valid : ndarray of shape (K,), bool
            The markers to measure (the others are returned as given).

        Returns
        -------
        positions : ndarray of shape (K, 2)
            Correlated where the match is trusted, the given positions elsewhere.
        zncc : ndarray of shape (K,)
            The match's ZNCC (NaN where none was computed).
        sigma : ndarray of shape (K, 2)
            The displacement's std (row, col) px where the correlation was used, NaN
            elsewhere.
        """
        out = np.array(positions, float)
        zncc = np.full(len(out), np.nan)
        sigma = np.full((len(out), 2), np.nan)
        idx = np.flatnonzero(
            valid & np.isfinite(self.centres).all(axis=1) & np.isfinite(out).all(axis=1)
        )
        if len(idx) == 0:
            return out, zncc, sigma
        guess = self.warps[idx].copy()
        guess[:, :, 2] = out[idx] - self.centres[idx]
        res = correlate_subsets(
            self.reference,
            image,
            self.centres[idx],
            subset_half=self.half,
            step=self.step,
            initial_warps=guess,
            reference_coeffs=self._grad_coef,
            raw_coeffs=self._raw_coef,
        )
        moved = np.hypot(*(res.positions - out[idx]).T)
        ok = res.converged & (res.zncc >= MIN_ZNCC) & (moved <= self.max_shift)
        zncc[idx] = res.zncc
        used = idx[ok]
        out[used] = res.positions[ok]
        sigma[used] = res.sigma[ok]
        self.warps[used] = res.warps[ok]
        return out, zncc, sigma


def refine_paraboloid(
    image: np.ndarray, positions: np.ndarray, kernel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of elliptic paraboloids fitted to the dot filter around each position.

    The dot filter's response (:func:`~.dots.filter_at`, eq. 3) is taken on the 5 x 5
    pixels around each rounded position; its maximum within the inner 3 x 3 and that
    maximum's 3 x 3 neighbourhood are fitted by least squares with
    ``z = a + b y + c x + d y^2 + e y x + f x^2``, whose vertex is the dot's centre.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The frame, grey.
    positions : ndarray of shape (K, 2)
        Approximate dot centres (row, col) px, within a pixel.
    kernel : ndarray
        The dot filter (:func:`~.dots.dot_kernel`).

    Returns
    -------
    positions : ndarray of shape (K, 2)
        The vertices (row, col) px; the given positions where the fit fails.
    ok : ndarray of shape (K,), bool
        Where the paraboloid is elliptic with a maximum within a pixel of its centre.
    """
    pos = np.asarray(positions, float).reshape(-1, 2)
    good = np.isfinite(pos).all(axis=1)
    out = pos.copy()
    ok = np.zeros(len(pos), bool)
    if not good.any():
        return out, ok
    base = np.rint(pos[good]).astype(int)
    offsets = np.stack(np.mgrid[-2:3, -2:3], axis=-1).reshape(-1, 2)
    points = (base[:, None, :] + offsets[None]).reshape(-1, 2)
    points = np.clip(points, 0, np.array(image.shape) - 1)
    resp = filter_at(image, points, kernel).reshape(-1, 5, 5)
    inner = resp[:, 1:4, 1:4].reshape(len(base), 9).argmax(axis=1)
    ci, cj = 1 + inner // 3, 1 + inner % 3
    rows = ci[:, None, None] + np.arange(-1, 2)[None, :, None]
    cols = cj[:, None, None] + np.arange(-1, 2)[None, None, :]
    patch = resp[np.arange(len(base))[:, None, None], rows, cols].reshape(len(base), 9)
    _, b, c, d, e, f = (patch @ _FIT.T).T
    det = 4 * d * f - e * e
    with np.errstate(divide="ignore", invalid="ignore"):
        dy = (e * c - 2 * f * b) / det
        dx = (e * b - 2 * d * c) / det
    fine = (d < 0) & (det > 0) & (np.abs(dy) <= 1) & (np.abs(dx) <= 1)
    vertex = base + np.stack([ci - 2 + dy, cj - 2 + dx], axis=1)
    sel = np.flatnonzero(good)
    out[sel[fine]] = vertex[fine]
    ok[sel] = fine
    return out, ok
