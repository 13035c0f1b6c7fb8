"""Dot detection: the eq. 3 filter, local maxima, and the sub-pixel vertex of each dot.

Three steps of section 2.2, each a function:

1. :func:`filter_dots` convolves the grey image with the zero-DC "dot" mask of eq. 3
   (:func:`dot_kernel`), so that every dark dot becomes a smooth bright peak and the
   paper's brightness and its slow variations vanish;
2. :func:`find_maxima` keeps the local maxima above a threshold
   (:func:`default_threshold` needs no tuning);
3. :func:`refine_subpixel` finds the centre of each dot to a few thousandths of a pixel.

Why not the paper's elliptic-paraboloid fit for step 3: a paraboloid fitted to the 3x3
or 5x5 samples around a peak is biased towards the nearest pixel ("pixel locking"), by
up to ~0.007 px, because the filtered peak is not a paraboloid. Instead we maximise the
*continuous* correlation of the image with a smooth, radially symmetric, zero-mean dot
template, ``C(c) = -sum_p I(p) h(|p - c|^2)``, by Newton's method with the analytic
gradient and Hessian of ``h``. For any centrally symmetric dot (a disc, or the ellipse
it becomes under stretch and shear) and a symmetric ``h``, ``C`` is symmetric about the
dot centre, so its maximum *is* the centre, whatever the sub-pixel phase; the only
residual error comes from sampling a smooth product, far below 0.001 px on blurred dots.
Because ``h`` has zero mean and is symmetric, a constant or linearly varying
background (illumination fall-off) does not move the maximum. A template shaped like
the dot (a soft-edged disc of the dot's radius) is close to the matched filter, so the
estimator stays near the Cramér-Rao bound under sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import fftconvolve
from skimage.feature import peak_local_max

__all__ = [
    "Detections",
    "DotTemplate",
    "default_threshold",
    "detect_dots",
    "dot_kernel",
    "filter_dots",
    "find_maxima",
    "refine_subpixel",
]


def dot_kernel(res_px_per_mm: float, dot_mm: float = 0.2) -> np.ndarray:
    """The linear "dot" filter mask of eq. 3, for dots of diameter ``dot_mm``.

    Eq. 3 is ``h(r) = sinc(10 pi r / RES)`` for ``r <= 0.2 RES``, written for 0.2 mm
    dots: the sinc's first zero falls on the dot's edge (r = 0.1 mm) and the mask ends
    at its second zero (r = 0.2 mm). For a dot of diameter ``D`` the same design reads
    ``h(r) = sinc(2 pi r / (D RES))`` for ``r <= D RES``. In the continuum its integral
    is exactly zero (zero DC); the small discrete residue is removed here.

    Parameters
    ----------
    res_px_per_mm : float
        RES, image resolution in px/mm.
    dot_mm : float
        Printed dot diameter in mm.

    Returns
    -------
    kernel : ndarray of shape (2K + 1, 2K + 1)
        Positive in the dot, negative in the ring around it, summing to zero.
    """
    d_px = dot_mm * res_px_per_mm
    if d_px < 1.0:
        raise ValueError(
            f"dots of {dot_mm:g} mm are {d_px:.2f} px across at {res_px_per_mm:g} px/mm: "
            "too small to locate; photograph closer or give the right --res/--dot-mm"
        )
    half = int(np.ceil(d_px))
    v, u = np.mgrid[-half : half + 1, -half : half + 1]
    r = np.hypot(v, u)
    x = 2 * np.pi * r / d_px
    kernel = np.where(r <= d_px, np.sinc(x / np.pi), 0.0)
    inside = r <= d_px
    kernel[inside] -= kernel[inside].mean()
    return kernel


def filter_dots(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Eq. 2: the dot-filtered image, in which dark dots give maxima.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey image, bright paper and dark dots.
    kernel : ndarray
        Mask from :func:`dot_kernel`.

    Returns
    -------
    response : ndarray of shape (M, N), float32
        ``-(image * kernel)``; the sign makes dark dots positive.
    """
    # FFT convolution: the mask is 2 dot diameters wide, tens of pixels at full size.
    out = fftconvolve(np.asarray(image, dtype=np.float32), -kernel.astype(np.float32), "same")
    return out.astype(np.float32, copy=False)


def default_threshold(response: np.ndarray, pitch_px: float) -> float:
    """A threshold on the filtered image that separates dots from paper texture.

    The number of printed dots in view is known from the pitch (one per pitch squared).
    The reference height is the median of that many highest maxima, which are dots
    even when fibres and dust add false maxima; the threshold is 40 % of it. Dots
    vary in print density by far less than that, while paper texture and most fibres
    give maxima well below it.
    """
    min_distance = max(1, int(0.35 * pitch_px))
    peaks = peak_local_max(response, min_distance=min_distance, exclude_border=False)
    if len(peaks) == 0:
        return float("inf")
    heights = np.sort(response[tuple(peaks.T)])[::-1]
    expected = max(1, int(round(response.size / pitch_px**2)))
    reference = np.median(heights[:expected])
    return float(0.4 * reference)


def find_maxima(response: np.ndarray, threshold: float, min_distance: int) -> np.ndarray:
    """Local maxima of ``response`` above ``threshold``, as integer (row, col), shape (K, 2)."""
    return peak_local_max(
        response,
        min_distance=max(1, int(min_distance)),
        threshold_abs=threshold,
        exclude_border=False,
    )


# Gauss-Legendre nodes over the unit pixel: the template is integrated over each pixel,
# as the sensor integrates the image. A pixel-integrated template sums to the same value
# at every sub-pixel phase, so a background level cannot pull the centre (without it,
# dots of half the pitch show ~0.003 px of pixel locking).
_GL = 3
_gl_x, _gl_w = np.polynomial.legendre.leggauss(_GL)
_PIXEL_NODES = [(0.5 * a, 0.5 * b) for a in _gl_x for b in _gl_x]
_PIXEL_WEIGHTS = [0.25 * wa * wb for wa in _gl_w for wb in _gl_w]


@dataclass(frozen=True, eq=False)
class DotTemplate:
    """The smooth symmetric template used for sub-pixel refinement.

    ``h(q) = w(q) (p(q) - c)`` as a function of ``q = r**2``: a disc of radius ``radius``
    with a logistic edge of width ``edge``, a flat-topped window that falls smoothly to
    zero at ``support``, and the constant ``c`` making its integral zero. Written in
    ``q`` so that it is smooth at the centre and its derivatives are cheap.
    """

    radius: float
    edge: float
    flat: float
    support: float
    offset: float
    table: np.ndarray | None = None
    table_step: float = 1.0

    @classmethod
    def for_dot(cls, radius_px: float, pitch_px: float) -> DotTemplate:
        edge = 0.8 + 0.1 * radius_px
        # The template must not reach the neighbouring dots' blurred edges.
        support = min(radius_px + 4 * edge + 1.0, pitch_px - radius_px - 2.5 * edge)
        support = max(support, radius_px + edge)
        flat = min(radius_px + 2 * edge, 0.5 * (radius_px + support))
        t = cls(radius_px, edge, flat, support, 0.0)
        q = np.linspace(0.0, support**2, 20001)
        w = t._window(q)[0]
        p = t._profile(q)[0]
        # Integral over the plane of f(r^2) is pi * integral of f(q) dq.
        offset = float(np.trapezoid(w * p, q) / np.trapezoid(w, q))
        exact = cls(radius_px, edge, flat, support, offset)
        # The Newton loop evaluates h, h' and h'' millions of times per frame: tabulate
        # them in q and interpolate linearly. The tabulated template is still radial, so
        # the symmetry argument holds exactly; the table is fine enough (8192
        # steps over the support) that the interpolated derivatives are smooth to 1e-7.
        step = support**2 / 8192
        q = np.arange(0.0, support**2 + 2 * step, step)
        table = np.stack(exact._exact_values(q), axis=0)
        table[:, q >= support**2] = 0.0
        # Six contiguous rows: h, h', h'' at the knots, then their slopes to the next knot.
        table = np.concatenate([table[:, :-1], np.diff(table, axis=1)], axis=0)
        return cls(radius_px, edge, flat, support, offset, np.ascontiguousarray(table), step)

    def _profile(self, q):
        s = 2.0 * self.radius * self.edge
        z = np.clip((q - self.radius**2) / s, -60, 60)
        e = np.exp(z)
        p = 1.0 / (1.0 + e)
        dp = -e * p * p / s
        d2p = dp * (1.0 - 2.0 * (1.0 - p)) / s
        return p, dp, d2p

    def _window(self, q):
        a, b = self.flat**2, self.support**2
        t = np.clip((q - a) / (b - a), 0.0, 1.0)
        # Smootherstep: continuous up to the second derivative at both ends.
        w = 1.0 - t**3 * (10 - 15 * t + 6 * t * t)
        dw = -30 * t * t * (1 - t) ** 2 / (b - a)
        d2w = -60 * t * (1 - t) * (1 - 2 * t) / (b - a) ** 2
        return w, dw, d2w

    def values(self, q):
        """``h``, ``dh/dq`` and ``d2h/dq2`` at ``q = r**2`` (zero beyond the support)."""
        if self.table is None:
            return self._exact_values(q)
        t = self.table
        last = t.shape[1] - 1
        pos = np.minimum(q * (1.0 / self.table_step), last)
        i = pos.astype(np.intp)
        f = pos - i
        # np.take on contiguous 1-D rows is several times faster than fancy indexing.
        return tuple(np.take(t[j], i) + f * np.take(t[j + 3], i) for j in range(3))

    def _exact_values(self, q):
        p, dp, d2p = self._profile(q)
        w, dw, d2w = self._window(q)
        pc = p - self.offset
        return w * pc, dw * pc + w * dp, d2w * pc + 2 * dw * dp + w * d2p


def _footprint(tpl: DotTemplate) -> np.ndarray:
    """Pixel offsets (P, 2) that can meet the template: within its support plus the
    half-pixel of rounding and the quadrature nodes."""
    k = int(np.ceil(tpl.support)) + 1
    oy, ox = np.mgrid[-k : k + 1, -k : k + 1]
    inside = oy**2 + ox**2 <= (tpl.support + 1.5) ** 2
    return np.stack([oy[inside], ox[inside]], axis=1)


def _newton_step(img, c, tpl, offsets, nodes, weights):
    """One Newton step of the template correlation for the dots at ``c`` (all inside)."""
    base = np.round(c).astype(int)
    rows = base[:, 0, None] + offsets[None, :, 0]
    cols = base[:, 1, None] + offsets[None, :, 1]
    patch = img[rows, cols]
    patch = patch - patch.mean(axis=1, keepdims=True)
    ry = rows - c[:, 0, None]
    rx = cols - c[:, 1, None]
    gy = gx = hyy = hxx = hyx = h_sum = 0.0
    for (uy, ux), wq in zip(nodes, weights, strict=True):
        dy, dx = ry + uy, rx + ux
        h, h1, h2 = tpl.values(dy * dy + dx * dx)
        ph1, ph2 = patch * (wq * h1), patch * (wq * h2)
        # C = -sum I h;  grad = 2 sum I h' d;  Hess = -4 sum I h'' d d^T - 2 sum I h' 1.
        s1 = ph1.sum(axis=1)
        gy = gy + 2 * np.sum(ph1 * dy, axis=1)
        gx = gx + 2 * np.sum(ph1 * dx, axis=1)
        ph2y = ph2 * dy
        hyy = hyy - 4 * np.sum(ph2y * dy, axis=1) - 2 * s1
        hyx = hyx - 4 * np.sum(ph2y * dx, axis=1)
        hxx = hxx - 4 * np.sum(ph2 * dx * dx, axis=1) - 2 * s1
        h_sum = h_sum + wq * np.sum(patch * h, axis=1)
    det = hyy * hxx - hyx * hyx
    # A maximum needs a negative-definite Hessian; elsewhere step up the gradient.
    concave = (det > 0) & (hyy < 0)
    safe = np.where(concave, det, 1.0)
    sy = np.where(concave, -(hxx * gy - hyx * gx) / safe, 0.5 * np.sign(gy))
    sx = np.where(concave, -(hyy * gx - hyx * gy) / safe, 0.5 * np.sign(gx))
    step = np.stack([sy, sx], axis=1)
    norm = np.hypot(sy, sx)
    # Never jump more than a pixel: far from the peak the quadratic model is wrong.
    step *= np.minimum(1.0, 1.0 / np.maximum(norm, 1e-300))[:, None]
    return step, norm, -h_sum


def refine_subpixel(
    image: np.ndarray,
    peaks: np.ndarray,
    dot_radius_px: float,
    pitch_px: float,
    iterations: int = 8,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel dot centres by maximising the continuous template correlation.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey image (dark dots).
    peaks : ndarray of shape (K, 2)
        Starting points (row, col), within about a dot radius of the centres.
    dot_radius_px : float
        Dot radius in px.
    pitch_px : float
        Grid pitch in px (limits the template's reach).
    iterations : int
        Maximum Newton steps of each of the two phases.

    Returns
    -------
    positions : ndarray of shape (K, 2)
        Refined (row, col); NaN where refinement failed.
    ok : ndarray of shape (K,), bool
        Converged, stayed within a dot radius of the start, and not cut by the border.
    strength : ndarray of shape (K,)
        The correlation at the centre divided by the template energy: the dot's depth
        (contrast). A quality measure: fibres and half-printed dots are weak.

    Notes
    -----
    Each step solves ``H d = -g`` with the analytic gradient ``g`` and Hessian ``H`` of
    ``C(c) = -sum_p (I(p) - mean) h(|p - c|^2)`` over a window around ``c``. A first
    phase samples ``h`` at pixel centres (cheap, converges to ~0.003 px); the second
    integrates ``h`` over each pixel by Gauss-Legendre quadrature, which removes the
    pixel-phase dependence, and polishes the centre to ~1e-5 px, usually in one step.
    """
    tpl = DotTemplate.for_dot(dot_radius_px, pitch_px)
    img = np.asarray(image, dtype=np.float64)
    start = np.asarray(peaks, dtype=np.float64).reshape(-1, 2)
    c = start.copy()
    offsets = _footprint(tpl)
    k = int(np.abs(offsets).max())
    m, n = img.shape
    ok = np.isfinite(c).all(axis=1)
    strength = np.zeros(len(c))
    converged = np.zeros(len(c), dtype=bool)
    # Newton converges quadratically: after a step of length s the error left is about
    # s**2 / radius, so a last step under 0.005 px leaves ~1e-5 px and needs no repeat.
    phases = (([(0.0, 0.0)], [1.0], 0.02), (_PIXEL_NODES, _PIXEL_WEIGHTS, 0.005))
    for nodes, weights, tolerance in phases:
        active = ok.copy()
        for _ in range(iterations):
            base = np.round(np.where(ok[:, None], c, 0)).astype(int)
            inside = (base[:, 0] - k >= 0) & (base[:, 0] + k < m)
            inside &= (base[:, 1] - k >= 0) & (base[:, 1] + k < n)
            ok &= inside
            active &= ok
            idx = np.flatnonzero(active)
            if len(idx) == 0:
                break
            step, norm, st = _newton_step(img, c[idx], tpl, offsets, nodes, weights)
            c[idx] += step
            strength[idx] = st
            done = norm < tolerance
            converged[idx] = done
            active[idx[done]] = False
    energy = np.sum(tpl.values(np.sum(offsets**2, axis=1).astype(float))[0] ** 2)
    ok &= converged & (np.hypot(*(c - start).T) <= max(dot_radius_px, 1.0))
    c[~ok] = np.nan
    return c, ok, strength / energy


@dataclass(frozen=True)
class Detections:
    """Dots found in one image (or its ROI)."""

    positions: np.ndarray
    strength: np.ndarray
    maxima: np.ndarray
    threshold: float


def detect_dots(
    image: np.ndarray,
    res_px_per_mm: float,
    dot_mm: float,
    pitch_mm: float = 1.0,
    threshold: float | None = None,
    bbox: tuple[int, int, int, int] | None = None,
) -> Detections:
    """Filter, find maxima and refine: every dot of ``image`` (inside ``bbox``).

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey frame in [0, 1].
    res_px_per_mm, dot_mm, pitch_mm : float
        RES, dot diameter and grid pitch.
    threshold : float, optional
        Threshold on the filtered image; :func:`default_threshold` when omitted.
    bbox : (row0, col0, row1, col1), optional
        Work only in this box of the image (the ROI's bounding box); positions are still
        returned in full-frame coordinates.

    Returns
    -------
    Detections
        ``positions`` (K, 2) refined (row, col) of the dots whose refinement succeeded,
        their ``strength``, the integer ``maxima`` and the ``threshold`` used.
    """
    pitch_px = res_px_per_mm * pitch_mm
    radius = 0.5 * dot_mm * res_px_per_mm
    kernel = dot_kernel(res_px_per_mm, dot_mm)
    r0, c0 = 0, 0
    crop = image
    if bbox is not None:
        # A margin of one kernel keeps the filter exact at the ROI's edge.
        pad = kernel.shape[0]
        r0, c0 = max(int(bbox[0]) - pad, 0), max(int(bbox[1]) - pad, 0)
        r1 = min(int(np.ceil(bbox[2])) + pad + 1, image.shape[0])
        c1 = min(int(np.ceil(bbox[3])) + pad + 1, image.shape[1])
        crop = image[r0:r1, c0:c1]
    response = filter_dots(crop, kernel)
    if threshold is None:
        threshold = default_threshold(response, pitch_px)
    maxima = find_maxima(response, threshold, int(0.35 * pitch_px))
    positions, ok, strength = refine_subpixel(crop, maxima, radius, pitch_px)
    offset = np.array([r0, c0])
    return Detections(positions[ok] + offset, strength[ok], maxima + offset, float(threshold))
