"""Subset correlation refinement of grid markers: inverse-compositional Gauss-Newton.

Each marker's subset (a square of reference pixels around its frame-0 centre, the dot
and the paper around it) is matched in a later frame by an affine (first-order) warp
that minimises the zero-normalised sum of squared differences (ZNSSD), by the
inverse-compositional Gauss-Newton iteration (IC-GN, Baker & Matthews 2004; Pan et al.
2013 for ZNSSD). The reference side is fixed, so the Jacobian and Hessian are computed
once per subset; only the current frame is interpolated, with an interpolating cubic
B-spline (the coefficients of :func:`scipy.ndimage.spline_filter`, by :func:`spline_coefficients`).

Why the reference pixels are taken at integer positions: the reference then needs no
interpolation at all, and the subset centre (the marker) is kept exact by measuring the
local coordinates from it, ``xi = x - centre``, so the warp's translation is the
displacement of the marker itself whatever its sub-pixel phase.

Only numpy, scipy and numba are imported: the module can be used on its own.

Conventions: (row, col) order everywhere; a warp is a (2, 3) matrix ``W`` that maps the
local reference coordinates ``xi = x_ref - centre`` to ``x_image = centre + W @ (xi_r,
xi_c, 1)``; the identity is ``[[1, 0, 0], [0, 1, 0]]``, ``W[:, 2]`` is the displacement
and ``W[:, :2] - I`` the displacement gradient.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage as ndi

__all__ = [
    "SubsetResult",
    "correlate_sequence",
    "correlate_subsets",
    "gradient_coefficients",
    "spline_coefficients",
    "subset_geometry",
]

#: Subset side over the pitch: the dot and a ring of paper, no neighbouring dot.
SUBSET_FRACTION = 0.8
#: Sampled points per subset side above which the subset is sampled every ``step`` px.
MAX_SAMPLES_PER_SIDE = 81
#: Parameters of the affine warp: two translations and four gradient terms.
N_PARAMS = 6
#: Smoothing (px) of the reference for its gradients (see :func:`correlate_subsets`).
GRADIENT_SIGMA = 0.7
#: Relative curvature below which a warp direction is left out of the steps.
RCOND = 1e-6
#: Pole of the cubic B-spline's recursive prefilter (Unser 1999).
_POLE = np.sqrt(3.0) - 2.0
#: Terms of the causal filter's mirror start: ``_POLE**30`` is 7e-18.
_HORIZON = 30


@dataclass(frozen=True)
class SubsetResult:
    """Per-marker result of :func:`correlate_subsets`.

    Attributes
    ----------
    positions : ndarray of shape (K, 2)
        Where each marker's centre is in the image, (row, col) px; NaN where the subset
        left the image.
    warps : ndarray of shape (K, 2, 3)
        The affine warp of each subset (module docstring for the convention).
    zncc : ndarray of shape (K,)
        Zero-normalised cross-correlation of the subset with the warped image, in
        [-1, 1]; NaN where no match was computed.
    sigma : ndarray of shape (K, 2)
        Standard deviation of the displacement (row, col) px from the Gauss-Newton
        Hessian and the residual, ``sqrt(diag(s^2 H^-1))``; it holds the noise of both
        images (the residual carries both).
    converged : ndarray of shape (K,), bool
        Whether the update fell below ``tol`` within ``max_iter`` iterations with the
        subset inside the image.
    iterations : ndarray of shape (K,), int
        Gauss-Newton iterations taken.
    """

    positions: np.ndarray
    warps: np.ndarray
    zncc: np.ndarray
    sigma: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray


def subset_geometry(pitch_px: float, fraction: float = SUBSET_FRACTION) -> tuple[int, int]:
    """The default subset half-width and sampling step for a grid pitch.

    Rule: the subset is a square of side ``fraction * pitch`` (0.8 pitch: the dot and a
    ring of paper, never a neighbour's dot, which would make the subset's match depend
    on two markers). Above :data:`MAX_SAMPLES_PER_SIDE` points a side, the subset is
    sampled every ``step`` px so that the work per marker stays bounded on high
    resolution frames; the precision then drops by about ``step`` (fewer pixels).

    Parameters
    ----------
    pitch_px : float
        Grid pitch in px.
    fraction : float
        Subset side over the pitch.

    Returns
    -------
    subset_half : int
        Half-width in px: the subset spans ``-subset_half .. subset_half``.
    step : int
        Sampling step in px (1: every pixel).
    """
    half = max(2, round(0.5 * fraction * pitch_px))
    step = max(1, int(np.ceil((2 * half + 1) / MAX_SAMPLES_PER_SIDE)))
    return half, step


def spline_coefficients(image: np.ndarray) -> np.ndarray:
    """Cubic B-spline coefficients of ``image`` (interpolating, mirror boundary).

    Parameters
    ----------
    image : ndarray of shape (M, N)
        A grey frame.

    Returns
    -------
    ndarray of shape (M, N), float64
        The coefficients :func:`correlate_subsets` interpolates; computing them once per
        frame and passing them saves the prefilter on repeated calls.
    """
    image = np.ascontiguousarray(image, float)
    if image.ndim != 2 or min(image.shape) < 2 * _HORIZON:
        return ndi.spline_filter(image, order=3, mode="mirror")
    # The same recursion as scipy's (gain 6, causal then anticausal pass, mirror
    # boundary) in numba: the column pass runs over blocks of whole rows instead of
    # strided columns, and both passes split across the cores; equal to
    # ndi.spline_filter within 1e-14 relative.
    out = np.empty_like(image)
    _prefilter_rows(image, out)
    _prefilter_cols(out)
    return out


@numba.njit(cache=True, parallel=True)
def _prefilter_rows(x: np.ndarray, out: np.ndarray) -> None:
    """Cubic B-spline prefilter of each row of ``x`` into ``out`` (mirror boundary)."""
    n = x.shape[1]
    z = _POLE
    for i in numba.prange(x.shape[0]):
        # Mirror start of the causal pass: sum of z**k x[k], truncated at the horizon.
        s = 0.0
        zk = 1.0
        for k in range(_HORIZON):
            s += zk * x[i, k]
            zk *= z
        out[i, 0] = 6.0 * s
        for k in range(1, n):
            out[i, k] = 6.0 * x[i, k] + z * out[i, k - 1]
        out[i, n - 1] = (z / (z * z - 1.0)) * (out[i, n - 1] + z * out[i, n - 2])
        for k in range(n - 2, -1, -1):
            out[i, k] = z * (out[i, k + 1] - out[i, k])


@numba.njit(cache=True, parallel=True)
def _prefilter_cols(a: np.ndarray) -> None:
    """Cubic B-spline prefilter of each column of ``a`` in place (mirror boundary)."""
    m, n = a.shape
    z = _POLE
    block = 64
    for b in numba.prange((n + block - 1) // block):
        j0 = b * block
        j1 = min(n, j0 + block)
        start = np.zeros(j1 - j0)
        zk = 1.0
        for k in range(_HORIZON):
            for j in range(j0, j1):
                start[j - j0] += zk * a[k, j]
            zk *= z
        for j in range(j0, j1):
            a[0, j] = 6.0 * start[j - j0]
        for k in range(1, m):
            for j in range(j0, j1):
                a[k, j] = 6.0 * a[k, j] + z * a[k - 1, j]
        end = z / (z * z - 1.0)
        for j in range(j0, j1):
            a[m - 1, j] = end * (a[m - 1, j] + z * a[m - 2, j])
        for k in range(m - 2, -1, -1):
            for j in range(j0, j1):
                a[k, j] = z * (a[k + 1, j] - a[k, j])


def gradient_coefficients(reference: np.ndarray, sigma: float = 0.0) -> np.ndarray:
    """Spline coefficients of the reference, smoothed by ``sigma`` px, for its gradients.

    Parameters
    ----------
    reference : ndarray of shape (M, N)
        The reference frame.
    sigma : float
        Gaussian smoothing in px (0: none).

    Returns
    -------
    ndarray of shape (M, N), float64
    """
    ref = np.asarray(reference, float)
    if sigma > 0:
        ref = ndi.gaussian_filter(ref, sigma, mode="mirror")
    return spline_coefficients(ref)


@numba.njit(cache=True, inline="always")
def _bspline3(coef: np.ndarray, r: float, c: float) -> float:
    """Cubic B-spline value at (r, c); the caller keeps the taps inside ``coef``."""
    r0 = int(np.floor(r))
    c0 = int(np.floor(c))
    t = r - r0
    s = c - c0
    wr0 = (1.0 - t) ** 3 / 6.0
    wr1 = (3.0 * t**3 - 6.0 * t**2 + 4.0) / 6.0
    wr2 = (-3.0 * t**3 + 3.0 * t**2 + 3.0 * t + 1.0) / 6.0
    wr3 = t**3 / 6.0
    wc0 = (1.0 - s) ** 3 / 6.0
    wc1 = (3.0 * s**3 - 6.0 * s**2 + 4.0) / 6.0
    wc2 = (-3.0 * s**3 + 3.0 * s**2 + 3.0 * s + 1.0) / 6.0
    wc3 = s**3 / 6.0
    out = 0.0
    for i in range(4):
        wr = wr0 if i == 0 else wr1 if i == 1 else wr2 if i == 2 else wr3
        row = r0 - 1 + i
        out += wr * (
            wc0 * coef[row, c0 - 1]
            + wc1 * coef[row, c0]
            + wc2 * coef[row, c0 + 1]
            + wc3 * coef[row, c0 + 2]
        )
    return out


@numba.njit(cache=True)
def _reference_subset(
    ref: np.ndarray,
    grad_coef: np.ndarray,
    raw_coef: np.ndarray,
    centre: np.ndarray,
    half: int,
    step: int,
    noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """Zero-mean reference values, weights, steepest-descent images and mean of a subset.

    The gradient at an integer node of the cubic B-spline interpolant is the central
    difference of its coefficients (the cubic B-spline's slope at +-1 is -+1/2). Two
    sets: from the smoothed reference (``grad_coef``: the steps) and from the raw one
    (``raw_coef``: the sensitivity of the residual, for the uncertainty). The weights
    are the inverse noise variance ``noise[0] * value + noise[1]``, normalised.
    """
    n_side = 2 * half // step + 1
    n = n_side * n_side
    f = np.empty(n)
    wt = np.empty(n)
    jac = np.empty((n, 6))
    jac_raw = np.empty((n, 6))
    cr, cc = centre[0], centre[1]
    br = int(np.floor(cr + 0.5))
    bc = int(np.floor(cc + 0.5))
    rows, cols = ref.shape
    if br - half < 1 or bc - half < 1 or br + half > rows - 2 or bc + half > cols - 2:
        return f, wt, jac, jac_raw, 0.0, False
    k = 0
    for i in range(n_side):
        r = br - half + i * step
        xr = r - cr
        for j in range(n_side):
            c = bc - half + j * step
            xc = c - cc
            f[k] = ref[r, c]
            wt[k] = 1.0 / max(noise[0] * max(f[k], 0.0) + noise[1], 1e-12)
            for which in range(2):
                coef = grad_coef if which == 0 else raw_coef
                out = jac if which == 0 else jac_raw
                gr = 0.5 * (coef[r + 1, c] - coef[r - 1, c])
                gc = 0.5 * (coef[r, c + 1] - coef[r, c - 1])
                out[k, 0] = gr
                out[k, 1] = gc
                out[k, 2] = gr * xr
                out[k, 3] = gr * xc
                out[k, 4] = gc * xr
                out[k, 5] = gc * xc
            k += 1
    wt /= wt.mean()
    f_mean = np.sum(wt * f) / n
    f -= f_mean
    ff = np.sum(wt * f * f)
    if ff <= 0.0:
        return f, wt, jac, jac_raw, f_mean, False
    # ZNSSD ignores the image's offset and gain: the exact Gauss-Newton steepest-descent
    # images are orthogonal (in the weighted product) to the constant and to the subset
    # itself. Without this the dot's size and contrast trade against each other and the
    # scale converges slowly.
    _orthogonalise(jac, f, wt, ff)
    _orthogonalise(jac_raw, f, wt, ff)
    return f, wt, jac, jac_raw, f_mean, True


@numba.njit(cache=True)
def _orthogonalise(jac: np.ndarray, f: np.ndarray, wt: np.ndarray, ff: float) -> None:
    """``jac``'s columns minus their weighted mean and their projection on ``f``.

    Loops over the points rather than column slices: no temporaries per column.
    """
    n = jac.shape[0]
    mean = np.zeros(6)
    for k in range(n):
        for q in range(6):
            mean[q] += wt[k] * jac[k, q]
    proj = np.zeros(6)
    for k in range(n):
        for q in range(6):
            jac[k, q] -= mean[q] / n
            proj[q] += wt[k] * f[k] * jac[k, q]
    for k in range(n):
        for q in range(6):
            jac[k, q] -= f[k] * (proj[q] / ff)


@numba.njit(cache=True)
def _truncated_inverse(hess: np.ndarray, half: int) -> np.ndarray:
    """Inverse of the Hessian without its flat directions (relative curvature < RCOND).

    The gradient terms are scaled by the half-width (their effect at the subset edge)
    so that the curvatures compare; a direction no pixel constrains then takes no step
    instead of a huge one. The fixed point (zero gradient) is unchanged.
    """
    scale = np.ones(6)
    scale[2:] = 1.0 / half
    hs = hess * np.outer(scale, scale)
    vals, vecs = np.linalg.eigh(hs)
    inv_vals = np.where(vals > RCOND * vals.max(), 1.0 / vals, 0.0)
    hinv_s = (vecs * inv_vals) @ vecs.T
    return hinv_s * np.outer(scale, scale)


@numba.njit(cache=True)
def _compose_inverse(w: np.ndarray, dp: np.ndarray) -> np.ndarray:
    """``W o W(dp)^-1``, the inverse-compositional update of a (2, 3) warp."""
    a = 1.0 + dp[2]
    b = dp[3]
    c = dp[4]
    d = 1.0 + dp[5]
    det = a * d - b * c
    # Inverse of [[a, b, dp0], [c, d, dp1], [0, 0, 1]].
    ia, ib, ic, id_ = d / det, -b / det, -c / det, a / det
    it0 = -(ia * dp[0] + ib * dp[1])
    it1 = -(ic * dp[0] + id_ * dp[1])
    out = np.empty((2, 3))
    for row in range(2):
        out[row, 0] = w[row, 0] * ia + w[row, 1] * ic
        out[row, 1] = w[row, 0] * ib + w[row, 1] * id_
        out[row, 2] = w[row, 0] * it0 + w[row, 1] * it1 + w[row, 2]
    return out


@numba.njit(cache=True)
def _warped_values(
    img_coef: np.ndarray,
    centre: np.ndarray,
    w: np.ndarray,
    half: int,
    step: int,
    g: np.ndarray,
) -> bool:
    """The image at the subset's warped points into ``g``; False if one is off the image."""
    cr, cc = centre[0], centre[1]
    br = np.floor(cr + 0.5)
    bc = np.floor(cc + 0.5)
    rows, cols = img_coef.shape
    n_side = 2 * half // step + 1
    k = 0
    for i in range(n_side):
        xr = br + i * step - half - cr
        for j in range(n_side):
            xc = bc + j * step - half - cc
            pr = cr + w[0, 0] * xr + w[0, 1] * xc + w[0, 2]
            pc = cc + w[1, 0] * xr + w[1, 1] * xc + w[1, 2]
            if not (1.0 <= pr < rows - 2.0 and 1.0 <= pc < cols - 2.0):
                return False
            g[k] = _bspline3(img_coef, pr, pc)
            k += 1
    return True


@numba.njit(cache=True)
def _gn_gradient(
    f: np.ndarray, wt: np.ndarray, jac: np.ndarray, g: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """ZNSSD gradient ``J^T W r``, weighted residual variance and ZNCC at the current warp.

    NaN variance when the warped subset is flat (no match).
    """
    n = g.shape[0]
    g_mean = np.sum(wt * g) / n
    ff = 0.0
    gg = 0.0
    fg = 0.0
    for k in range(n):
        g[k] -= g_mean
        ff += wt[k] * f[k] * f[k]
        gg += wt[k] * g[k] * g[k]
        fg += wt[k] * f[k] * g[k]
    grad = np.zeros(6)
    if gg <= 0.0:
        return grad, np.nan, np.nan
    scale = np.sqrt(ff / gg)
    ssr = 0.0
    for k in range(n):
        res = f[k] - scale * g[k]
        ssr += wt[k] * res * res
        for q in range(6):
            grad[q] += wt[k] * jac[k, q] * res
    var = ssr / max(n - N_PARAMS - 2, 1)
    return grad, var, fg / np.sqrt(ff * gg)


@numba.njit(cache=True)
def _solve_one(
    ref: np.ndarray,
    coefs: tuple[np.ndarray, np.ndarray, np.ndarray],
    centre: np.ndarray,
    w0: np.ndarray,
    half: int,
    step: int,
    noise: np.ndarray,
    max_iter: int,
    tol: float,
    out_w: np.ndarray,
    out_stats: np.ndarray,
) -> None:
    """IC-GN of one subset; ``out_stats`` = (zncc, var_r, var_c, converged, iterations)."""
    grad_coef, raw_coef, img_coef = coefs
    out_stats[:] = np.nan
    out_stats[3] = 0.0
    out_stats[4] = 0.0
    out_w[:, :] = w0
    f, wt, jac, jac_raw, ref_mean, inside = _reference_subset(
        ref, grad_coef, raw_coef, centre, half, step, noise
    )
    if not inside:
        return
    jw = jac * wt[:, None]
    hess = jw.T @ jac
    if np.linalg.cond(hess) > 1e12:  # a flat subset: no displacement to measure
        return
    # The uncertainty: the fixed point solves J^T W r = 0 while the residual moves with
    # the raw gradients, so cov = s^2 A^-1 H A^-T with A = J^T W J_raw (a sandwich: J is
    # smoothed).
    a_inv = np.linalg.inv(jw.T @ jac_raw)
    if noise[2] > 0:
        # A known noise model gives the variance itself: both frames' noise, each about
        # the reference's (the residual would miss part of the interpolated frame's,
        # which the spline smooths pointwise but not in the projection on J).
        var_px = 2.0 * (noise[0] * np.maximum(f + ref_mean, 0.0) + noise[1])
        cov_unit = a_inv @ ((jw * var_px[:, None]).T @ jw) @ a_inv.T
    else:
        cov_unit = a_inv @ hess @ a_inv.T
    hinv = _truncated_inverse(hess, half)
    g = np.empty(f.shape[0])
    w = w0.copy()
    for it in range(max_iter):
        out_stats[4] = it
        if not _warped_values(img_coef, centre, w, half, step, g):
            break
        grad, var, zncc = _gn_gradient(f, wt, jac, g)
        if not np.isfinite(var):
            break
        dp = -(hinv @ grad)
        w = _compose_inverse(w, dp)
        out_stats[0] = zncc
        if noise[2] > 0:
            var = 1.0
        out_stats[1] = var * cov_unit[0, 0]
        out_stats[2] = var * cov_unit[1, 1]
        out_stats[4] = it + 1
        size2 = dp[0] ** 2 + dp[1] ** 2 + half * half * np.sum(dp[2:] ** 2)
        if size2 < tol * tol:
            out_stats[3] = 1.0
            break
    out_w[:, :] = w


@numba.njit(cache=True, parallel=True)
def _solve_all(
    ref: np.ndarray,
    coefs: tuple[np.ndarray, np.ndarray, np.ndarray],
    centres: np.ndarray,
    warps: np.ndarray,
    half: int,
    step: int,
    noise: np.ndarray,
    max_iter: int,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """IC-GN of every subset, markers in parallel."""
    k_all = centres.shape[0]
    out_w = np.empty((k_all, 2, 3))
    stats = np.empty((k_all, 5))
    for k in numba.prange(k_all):
        _solve_one(
            ref,
            coefs,
            centres[k],
            warps[k],
            half,
            step,
            noise,
            max_iter,
            tol,
            out_w[k],
            stats[k],
        )
    return out_w, stats


def _as_warps(initial: np.ndarray | None, n: int) -> np.ndarray:
    """(n, 2, 3) warps from None (identity), (n, 2) displacements or (n, 2, 3) warps."""
    warps = np.zeros((n, 2, 3))
    warps[:, 0, 0] = warps[:, 1, 1] = 1.0
    if initial is None:
        return warps
    initial = np.asarray(initial, float)
    if initial.shape == (n, 2):
        warps[:, :, 2] = initial
        return warps
    if initial.shape != (n, 2, 3):
        raise ValueError(
            f"initial warps must be of shape ({n}, 2) or ({n}, 2, 3), not {initial.shape}"
        )
    return initial.copy()


def correlate_subsets(
    reference: np.ndarray,
    image: np.ndarray,
    centres: np.ndarray,
    *,
    subset_half: int,
    step: int = 1,
    initial_warps: np.ndarray | None = None,
    max_iter: int = 30,
    tol: float = 1e-5,
    gradient_sigma: float = GRADIENT_SIGMA,
    noise_model: tuple[float, float] | None = None,
    reference_coeffs: np.ndarray | None = None,
    raw_coeffs: np.ndarray | None = None,
    image_coeffs: np.ndarray | None = None,
) -> SubsetResult:
    """Match every marker's reference subset in ``image`` by an affine IC-GN.

    Parameters
    ----------
    reference : ndarray of shape (M, N)
        The reference frame (frame 0, or the updated reference), grey.
    image : ndarray of shape (M, N)
        The frame to measure.
    centres : ndarray of shape (K, 2)
        Marker centres in ``reference``, (row, col) px (e.g. the first frame's grid).
    subset_half : int
        Subset half-width in px (:func:`subset_geometry` gives the default rule, 0.4
        pitch).
    step : int
        Sample the subset every ``step`` px (1: every pixel).
    initial_warps : ndarray of shape (K, 2) or (K, 2, 3), optional
        Initial guess: displacements or whole warps (the previous frame's); identity
        when None. It must be within about a dot radius of the answer.
    max_iter : int
        Gauss-Newton iterations at most.
    tol : float
        Convergence: the update's displacement, with the gradient terms times
        ``subset_half`` (their effect at the subset's edge), below ``tol`` px.
    gradient_sigma : float
        Gaussian smoothing (px) of the reference for its gradients (the steepest-descent
        images) only; the matched values are the raw pixels, so the answer on
        noise-free frames is the same. Noise in the gradients would otherwise inflate
        the Hessian in the directions the subset hardly constrains (a round dot's
        rotation) and slow the iteration down to many steps, and would weight the
        pixels less well than the true gradients do.
    noise_model : (gain, floor), optional
        The sensor's noise variance as ``gain * value + floor`` (photon and read noise,
        in the images' units): the pixels are weighted by its inverse, which the
        Cramér-Rao bound of signal-dependent noise asks for (a dark dot is less noisy
        than the paper). Equal weights when None.
    reference_coeffs : ndarray of shape (M, N), optional
        ``gradient_coefficients(reference, gradient_sigma)`` when already computed.
    raw_coeffs : ndarray of shape (M, N), optional
        ``spline_coefficients(reference)`` when already computed.
    image_coeffs : ndarray of shape (M, N), optional
        ``spline_coefficients(image)`` when already computed.

    Returns
    -------
    SubsetResult
        Positions, warps, ZNCC, displacement std and convergence per marker.

    Raises
    ------
    ValueError
        Images of different shapes or not 2-D, centres not (K, 2), a subset half-width
        below 2 or a step below 1, or initial warps of the wrong shape.
    """
    reference = np.asarray(reference, float)
    image = np.asarray(image, float)
    if reference.ndim != 2 or reference.shape != image.shape:
        raise ValueError(
            f"reference and image must be 2-D of one shape, not {reference.shape} and "
            f"{image.shape}"
        )
    centres = np.asarray(centres, float).reshape(-1, 2)
    if subset_half < 2 or step < 1:
        raise ValueError(f"subset half {subset_half} must be >= 2 and step {step} >= 1")
    warps = _as_warps(initial_warps, len(centres))
    if reference_coeffs is None:
        reference_coeffs = gradient_coefficients(reference, gradient_sigma)
    if image_coeffs is None:
        image_coeffs = spline_coefficients(image)
    if raw_coeffs is None:
        raw_coeffs = spline_coefficients(reference)
    noise = np.array([0.0, 1.0, 0.0])
    if noise_model is not None:
        noise = np.array([*map(float, noise_model), 1.0])
    coefs = (
        np.asarray(reference_coeffs, float),
        np.asarray(raw_coeffs, float),
        np.asarray(image_coeffs, float),
    )
    out_w, stats = _solve_all(
        reference,
        coefs,
        centres,
        warps,
        int(subset_half),
        int(step),
        noise,
        int(max_iter),
        float(tol),
    )
    matched = np.isfinite(stats[:, 0])
    positions = np.where(matched[:, None], centres + out_w[:, :, 2], np.nan)
    return SubsetResult(
        positions=positions,
        warps=out_w,
        zncc=stats[:, 0],
        sigma=np.sqrt(stats[:, 1:3]),
        converged=stats[:, 3] == 1.0,
        iterations=stats[:, 4].astype(int),
    )


def _to3(w: np.ndarray) -> np.ndarray:
    """(K, 3, 3) homogeneous matrices of (K, 2, 3) warps."""
    out = np.zeros((len(w), 3, 3))
    out[:, :2] = w
    out[:, 2, 2] = 1.0
    return out


@dataclass(frozen=True)
class SequenceResult:
    """Per-frame results of :func:`correlate_sequence`, stacked over frames.

    Attributes
    ----------
    positions : ndarray of shape (F, K, 2)
        Marker positions per frame (frame 0: the given centres).
    warps : ndarray of shape (F, K, 2, 3)
        Total warp from frame 0's subsets to each frame.
    zncc, converged : ndarray of shape (F, K)
        As :class:`SubsetResult` against the reference in use at that frame.
    sigma : ndarray of shape (F, K, 2)
        Displacement std against the reference in use (reference updates add up).
    reference_frames : list of int
        The frames used as reference, in order (``[0]`` without updates).
    """

    positions: np.ndarray
    warps: np.ndarray
    zncc: np.ndarray
    sigma: np.ndarray
    converged: np.ndarray
    reference_frames: list[int]


def correlate_sequence(
    frames: Sequence[np.ndarray],
    centres: np.ndarray,
    *,
    subset_half: int,
    step: int = 1,
    update_strain: float | None = None,
    update_zncc: float | None = None,
    max_iter: int = 30,
    tol: float = 1e-5,
    gradient_sigma: float = GRADIENT_SIGMA,
    noise_model: tuple[float, float] | None = None,
) -> SequenceResult:
    """Track markers over a sequence: frame 0 as reference, previous warp as guess.

    Each frame starts from the previous frame's warp, extrapolated linearly from the
    two frames before (markers move steadily in a tensile test). The reference is
    frame 0 unless an update is asked for: when a marker's displacement gradient
    exceeds ``update_strain`` or its ZNCC drops below ``update_zncc``, the frame just
    measured becomes the reference for all markers (subsets re-cut around the current
    positions, warps composed), so that large strains stay within the affine subset's
    reach. Each update adds the new reference's noise to later displacements.

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        The frames; frame 0 is the first reference.
    centres : ndarray of shape (K, 2)
        Marker centres in frame 0, (row, col) px.
    subset_half, step, max_iter, tol, gradient_sigma, noise_model
        As :func:`correlate_subsets`.
    update_strain : float, optional
        Update the reference when any converged marker's largest displacement-gradient
        term exceeds this (e.g. 0.1); never when None.
    update_zncc : float, optional
        Update the reference when any converged marker's ZNCC falls below this.

    Returns
    -------
    SequenceResult
        Positions, total warps, ZNCC, std and convergence per frame and marker.
    """
    centres = np.asarray(centres, float).reshape(-1, 2)
    n_frames, k = len(frames), len(centres)
    positions = np.full((n_frames, k, 2), np.nan)
    warps = np.zeros((n_frames, k, 2, 3))
    zncc = np.full((n_frames, k), np.nan)
    sigma = np.full((n_frames, k, 2), np.nan)
    converged = np.zeros((n_frames, k), bool)
    ref = np.asarray(frames[0], float)
    ref_coef = gradient_coefficients(ref, gradient_sigma)
    raw_coef = spline_coefficients(ref)
    ref_centres = centres.copy()
    base = _as_warps(None, k)  # frame 0 -> reference, per marker
    positions[0], warps[0], zncc[0], converged[0] = centres, base, 1.0, True
    sigma[0] = 0.0
    refs = [0]
    rel_prev = _as_warps(None, k)
    rel_prev2 = rel_prev
    for i in range(1, n_frames):
        image = np.asarray(frames[i], float)
        img_coef = spline_coefficients(image)
        guess = rel_prev + (rel_prev - rel_prev2)
        res = correlate_subsets(
            ref,
            image,
            ref_centres,
            subset_half=subset_half,
            step=step,
            initial_warps=guess,
            max_iter=max_iter,
            tol=tol,
            gradient_sigma=gradient_sigma,
            noise_model=noise_model,
            reference_coeffs=ref_coef,
            raw_coeffs=raw_coef,
            image_coeffs=img_coef,
        )
        total = _compose_total(res.warps, base, ref_centres - centres)
        positions[i], warps[i], zncc[i] = res.positions, total, res.zncc
        sigma[i], converged[i] = res.sigma, res.converged
        rel_prev2, rel_prev = rel_prev, np.where(res.converged[:, None, None], res.warps, guess)
        if _wants_update(res, update_strain, update_zncc) and i < n_frames - 1:
            ref, ref_coef = image, gradient_coefficients(image, gradient_sigma)
            raw_coef = img_coef
            ref_centres = np.where(res.converged[:, None], res.positions, ref_centres)
            base = np.where(res.converged[:, None, None], total, base)
            rel_prev = rel_prev2 = _as_warps(None, k)
            refs.append(i)
    return SequenceResult(positions, warps, zncc, sigma, converged, refs)


def _compose_total(rel: np.ndarray, base: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Frame 0 -> image warps from reference -> image ``rel`` and frame 0 -> reference.

    With the reference subsets centred ``shift`` away from frame 0's centres:
    ``x = c0 + shift + R (B_lin xi)``, ``B`` without its translation (``shift``).
    """
    b_lin = base.copy()
    b_lin[:, :, 2] = 0.0
    total = np.einsum("kij,kjl->kil", _to3(rel), _to3(b_lin))[:, :2]
    total[:, :, 2] += shift
    return total


def _wants_update(res: SubsetResult, strain: float | None, zncc: float | None) -> bool:
    """Whether any converged marker asks for a reference update."""
    ok = res.converged
    if not ok.any():
        return False
    grad = res.warps[ok, :, :2] - np.eye(2)
    by_strain = strain is not None and np.abs(grad).max() > strain
    by_zncc = zncc is not None and np.nanmin(res.zncc[ok]) < zncc
    return bool(by_strain or by_zncc)
