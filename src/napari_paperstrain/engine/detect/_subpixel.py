"""Sub-pixel dot centres: Newton's method on the continuous template correlation.

The sub-pixel step of section 2.2 (see :mod:`._dots` for why not the paper's paraboloid). We
maximise ``C(c) = -sum_p (I(p) - mean) H(p - c)`` with the analytic gradient and Hessian
of ``H``, the pixel integral of a smooth, radially symmetric, zero-mean template ``h``
shaped like the dot. ``H`` keeps the central symmetry ``H(-d) = H(d)`` that makes ``C``
symmetric about the centre of any centrally symmetric dot.

``H`` is the dot template ``h`` integrated over each pixel, as the sensor integrates the
image: a pixel-integrated template sums to the same value at every sub-pixel phase, so a
background level cannot pull the centre (without it, dots of half the pitch show
~0.003 px of pixel locking). The integral over the pixel square (3x3 Gauss-Legendre) has
the square's symmetry: in polar terms ``H0(q) + H4(q) cos(4 theta) + ...`` with
``q = r**2``. It is tabulated once per template as ``H = A(q) + B(q) dy**2 dx**2``
(``cos 4 theta = 1 - 8 dy**2 dx**2 / q**2``), so a Newton step costs one table look-up
per pixel rather than nine evaluations of ``h``. The ``cos(8 theta)`` and higher terms
left out are ~1e-6 of ``h`` at full size; the centres match those of the nine-node sum
to 2e-5 px (7e-5 px for dots a few pixels across). The Hessian uses ``A`` alone: it
only sets the speed of convergence, while the gradient, which sets where Newton's
method stops, includes ``B``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["DotTemplate", "refine_subpixel", "template_support"]

_GL = 3
_gl_x, _gl_w = np.polynomial.legendre.leggauss(_GL)
_PIXEL_NODES = np.array([(0.5 * a, 0.5 * b) for a in _gl_x for b in _gl_x])
_PIXEL_WEIGHTS = np.array([0.25 * wa * wb for wa in _gl_w for wb in _gl_w])
_ANGLES = 16  # over the pi/2 period of the node set: exact far below table precision
_KNOTS = 8192  # table steps over the support
_BLOCK = 1 << 15  # pixels per block of dots: the block's temporaries stay in the cache
# A step shorter than this (px) keeps its Hessian for the next: over 0.1 px the Hessian
# of a dot a few pixels across changes by a few per cent, which only slows convergence.
_KEEP_HESSIAN_STEP = 0.1


def _tabulate(values: np.ndarray, step: float, end: float) -> np.ndarray:
    """Rows of values at the knots, then their slopes to the next knot (zero past end)."""
    q = np.arange(values.shape[1]) * step
    values = values.copy()
    values[:, q >= end] = 0.0
    table = np.concatenate([values[:, :-1], np.diff(values, axis=1)], axis=0)
    table = np.ascontiguousarray(table)
    table.flags.writeable = False
    return table


def _lookup(
    table: np.ndarray, step: float, q: np.ndarray, rows: tuple[int, ...] | None = None
) -> tuple[np.ndarray, ...]:
    """Linear interpolation of the tabulated ``rows`` (default: all) at ``q``."""
    half = table.shape[0] // 2
    pos = np.minimum(q * (1.0 / step), table.shape[1] - 1)
    i = pos.astype(np.intp)
    f = pos - i
    # np.take on contiguous 1-D rows is several times faster than fancy indexing.
    picked = range(half) if rows is None else rows
    return tuple(np.take(table[j], i) + f * np.take(table[j + half], i) for j in picked)


@dataclass(frozen=True, eq=False)
class DotTemplate:
    """The smooth symmetric template used for sub-pixel refinement.

    ``h(q) = w(q) (p(q) - c)`` as a function of ``q = r**2``: a disc of radius ``radius``
    with a logistic edge of width ``edge``, a flat-topped window that falls smoothly to
    zero at ``support``, and the constant ``c`` making its integral zero. Written in
    ``q`` so that it is smooth at the centre and its derivatives are cheap.
    ``table`` holds ``h`` at pixel centres, ``pixel_table`` its pixel integral as
    ``A, A', A'', B, B'`` (see the module docstring).

    Attributes
    ----------
    radius : float
        Radius of the disc (px): the dot's.
    edge : float
        Width of the disc's logistic edge (px).
    flat : float
        Radius (px) up to which the window is 1.
    support : float
        Radius (px) at which the window reaches zero: the template's reach.
    offset : float
        The constant ``c`` that makes the template's integral zero.
    table : ndarray or None
        ``h``, ``dh/dq``, ``d2h/dq2`` tabulated over ``q`` with their slopes, for linear
        interpolation; None: computed exactly.
    table_step : float
        Step of ``q`` between the columns of ``table``.
    pixel_table : ndarray or None
        The pixel-integrated template's ``A, A', A'', B, B'`` tabulated the same way.
    pixel_step : float
        Step of ``q`` between the columns of ``pixel_table``.
    """

    radius: float
    edge: float
    flat: float
    support: float
    offset: float
    table: np.ndarray | None = None
    table_step: float = 1.0
    pixel_table: np.ndarray | None = None
    pixel_step: float = 1.0

    @classmethod
    def for_dot(cls, radius_px: float, pitch_px: float) -> DotTemplate:
        """The template of a dot of radius ``radius_px`` on a grid of pitch ``pitch_px``.

        Parameters
        ----------
        radius_px : float
            Dot radius in px.
        pitch_px : float
            Grid pitch in px: the template stops short of the neighbouring dots
            (:func:`template_support`).

        Returns
        -------
        DotTemplate
            The tabulated template, cached per (radius, pitch).
        """
        return _template(float(radius_px), float(pitch_px))

    def _profile(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = 2.0 * self.radius * self.edge
        z = np.clip((q - self.radius**2) / s, -60, 60)
        e = np.exp(z)
        p = 1.0 / (1.0 + e)
        dp = -e * p * p / s
        d2p = dp * (1.0 - 2.0 * (1.0 - p)) / s
        return p, dp, d2p

    def _window(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b = self.flat**2, self.support**2
        t = np.clip((q - a) / (b - a), 0.0, 1.0)
        # Smootherstep: continuous up to the second derivative at both ends.
        w = 1.0 - t**3 * (10 - 15 * t + 6 * t * t)
        dw = -30 * t * t * (1 - t) ** 2 / (b - a)
        d2w = -60 * t * (1 - t) * (1 - 2 * t) / (b - a) ** 2
        return w, dw, d2w

    def values(
        self, q: np.ndarray, pixel: bool = False, rows: tuple[int, ...] | None = None
    ) -> tuple[np.ndarray, ...]:
        """``h``, ``dh/dq`` and ``d2h/dq2`` at ``q = r**2`` (zero beyond the support).

        With ``pixel`` the five rows ``A, dA/dq, d2A/dq2, B, dB/dq`` of the
        pixel-integrated template ``H = A(q) + B(q) dy**2 dx**2`` instead, or only those
        numbered in ``rows``.

        Parameters
        ----------
        q : ndarray
            Squared distances from the template's centre (px**2).
        pixel : bool, optional
            The pixel-integrated template's rows instead of ``h`` and its derivatives.
        rows : tuple of int, optional
            With ``pixel``, only these of the five rows (default: all).

        Returns
        -------
        tuple of ndarray
            One array shaped like ``q`` per row: three without ``pixel``, five (or those of
            ``rows``) with it.
        """
        if pixel and self.pixel_table is not None:
            return _lookup(self.pixel_table, self.pixel_step, q, rows)
        if self.table is None:
            return self._exact_values(q)
        return _lookup(self.table, self.table_step, q)

    def _exact_values(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, dp, d2p = self._profile(q)
        w, dw, d2w = self._window(q)
        pc = p - self.offset
        return w * pc, dw * pc + w * dp, d2w * pc + 2 * dw * dp + w * d2p


def template_support(radius_px: float, pitch_px: float) -> tuple[float, float]:
    """How far the sub-pixel template reaches from a dot's centre, and how far it would.

    Parameters
    ----------
    radius_px : float
        Dot radius, px.
    pitch_px : float
        Grid pitch, px.

    Returns
    -------
    used, wanted : float
        The template's support radius (px), and the one it would have on a roomy grid:
        beyond the dot's blurred edge. ``used < wanted`` when the neighbouring dots'
        edges are nearer: the template then ends on the dot's own blurred skirt, and a
        blur of 1 to 2 px biases the centres by 0.02 to 0.08 px (an accuracy audit).
    """
    edge = 0.8 + 0.1 * radius_px
    wanted = radius_px + 4 * edge + 1.0
    # The template must not reach the neighbouring dots' blurred edges.
    used = max(min(wanted, pitch_px - radius_px - 2.5 * edge), radius_px + edge)
    return used, wanted


@functools.lru_cache(maxsize=32)
def _template(radius_px: float, pitch_px: float) -> DotTemplate:
    edge = 0.8 + 0.1 * radius_px
    support, _ = template_support(radius_px, pitch_px)
    flat = min(radius_px + 2 * edge, 0.5 * (radius_px + support))
    t = DotTemplate(radius_px, edge, flat, support, 0.0)
    q = np.linspace(0.0, support**2, 20001)
    w = t._window(q)[0]
    p = t._profile(q)[0]
    # Integral over the plane of f(r^2) is pi * integral of f(q) dq.
    offset = float(np.trapezoid(w * p, q) / np.trapezoid(w, q))
    exact = DotTemplate(radius_px, edge, flat, support, offset)
    # The Newton loop evaluates h, h' and h'' millions of times per frame: tabulate them
    # in q and interpolate linearly. The tabulated template is still radial, so the
    # symmetry argument holds exactly; the table is fine enough (8192 steps over the
    # support) that the interpolated derivatives are smooth to 1e-7.
    step = support**2 / _KNOTS
    q = np.arange(0.0, support**2 + 2 * step, step)
    table = _tabulate(np.stack(exact._exact_values(q), axis=0), step, support**2)
    # Pixel integral on circles: the nodes have the square's symmetry, so a quarter turn
    # of evenly spaced directions resolves its cos(4 theta) part exactly.
    reach = support + 1.0  # the integral spreads h by up to a half pixel diagonal
    pstep = reach**2 / _KNOTS
    pq = np.arange(0.0, reach**2 + 2 * pstep, pstep)
    theta = (np.arange(_ANGLES) + 0.5) * (0.5 * np.pi / _ANGLES)
    d = np.sqrt(pq)[:, None, None] * np.stack([np.sin(theta), np.cos(theta)], -1)[None]
    pixel = np.zeros((len(pq), _ANGLES))
    for (uy, ux), wq in zip(_PIXEL_NODES, _PIXEL_WEIGHTS, strict=True):
        pixel += wq * exact._exact_values((d[..., 0] + uy) ** 2 + (d[..., 1] + ux) ** 2)[0]
    h0 = pixel.mean(axis=1)
    h4 = 2.0 * (pixel * np.cos(4 * theta)).mean(axis=1)
    # B = -8 H4 / q**2 is smooth at the centre (H4 grows as q**2) but 0/0 there: hold
    # its value inside half a pixel, where dy**2 dx**2 makes the term vanish anyway.
    q_min = max(0.25, pq[1])
    b4 = -8.0 * h4 / np.maximum(pq, q_min) ** 2
    b4[pq < q_min] = b4[np.searchsorted(pq, q_min)]
    a4 = h0 + h4
    # Derivatives in q by second-order differences: both are smooth on scales of q far
    # above the step, so they match the analytic ones to ~1e-7.
    a1 = np.gradient(a4, pstep, edge_order=2)
    a2 = np.gradient(a1, pstep, edge_order=2)
    b1 = np.gradient(b4, pstep, edge_order=2)
    ptable = _tabulate(np.stack([a4, a1, a2, b4, b1]), pstep, reach**2)
    return DotTemplate(radius_px, edge, flat, support, offset, table, step, ptable, pstep)


def _footprint(tpl: DotTemplate) -> np.ndarray:
    """Pixel offsets (P, 2) that can meet the template: within its support plus the
    half-pixel of rounding and the pixel integral's reach."""
    k = int(np.ceil(tpl.support)) + 1
    oy, ox = np.mgrid[-k : k + 1, -k : k + 1]
    inside = oy**2 + ox**2 <= (tpl.support + 1.5) ** 2
    return np.stack([oy[inside], ox[inside]], axis=1)


def _patches(image: np.ndarray, base: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Float64 pixels (K, P) of ``image`` at ``base + offsets``, mean removed per dot."""
    if image.flags.c_contiguous:
        # Gather from the flat frame (a view): cheaper than 2-D fancy indexing, and only
        # the gathered pixels are converted to float64, never the whole frame.
        flat = (base[:, 0] * image.shape[1] + base[:, 1])[:, None]
        patch = np.take(image.reshape(-1), flat + (offsets[:, 0] * image.shape[1] + offsets[:, 1]))
    else:
        patch = image[base[:, 0, None] + offsets[:, 0], base[:, 1, None] + offsets[:, 1]]
    patch = patch.astype(np.float64)
    patch -= patch.mean(axis=1, keepdims=True)
    return patch


def _newton_step(
    image: np.ndarray,
    c: np.ndarray,
    tpl: DotTemplate,
    offsets: np.ndarray,
    hessian: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One Newton step of the template correlation for the dots at ``c`` (all inside).

    ``hessian`` (K, 3: yy, yx, xx), when given, is used instead of computing it: the
    step then needs only the gradient, three of the five table rows, and returns no
    value (NaN). Returns the step, its length, the value and the Hessian used (NaN rows
    where it was not negative definite).
    """
    step = np.empty_like(c)
    value = np.full(len(c), np.nan)
    used = np.empty((len(c), 3)) if hessian is None else hessian
    off = offsets.astype(np.float64)
    chunk = max(1, _BLOCK // len(offsets))
    for a in range(0, len(c), chunk):
        cc = c[a : a + chunk]
        base = np.round(cc).astype(np.intp)
        patch = _patches(image, base, offsets)
        frac = cc - base
        dy = off[None, :, 0] - frac[:, 0, None]
        dx = off[None, :, 1] - frac[:, 1, None]
        dy2, dx2 = dy * dy, dx * dx
        q = dy2 + dx2
        if hessian is None:
            a0, a1, a2, b0, b1 = tpl.values(q, pixel=True)
        else:
            a1, b0, b1 = tpl.values(q, pixel=True, rows=(1, 3, 4))
        # C = -sum I H;  grad = sum I dH/dd;  Hess ~ -4 sum I A'' d d^T - 2 sum I A' 1.
        common = a1 + b1 * (dy2 * dx2)
        gy = 2 * np.vecdot(patch * dy, common + b0 * dx2)
        gx = 2 * np.vecdot(patch * dx, common + b0 * dy2)
        if hessian is None:
            s1 = np.vecdot(patch, a1)
            pa2y = patch * a2 * dy
            used[a : a + chunk, 0] = -4 * np.vecdot(pa2y, dy) - 2 * s1
            used[a : a + chunk, 1] = -4 * np.vecdot(pa2y, dx)
            used[a : a + chunk, 2] = -4 * np.vecdot(patch * a2 * dx, dx) - 2 * s1
            value[a : a + chunk] = -np.vecdot(patch, a0)
        hyy, hyx, hxx = used[a : a + chunk].T
        det = hyy * hxx - hyx * hyx
        # A maximum needs a negative-definite Hessian; elsewhere step up the gradient.
        concave = (det > 0) & (hyy < 0)
        safe = np.where(concave, det, 1.0)
        step[a : a + chunk, 0] = np.where(
            concave, -(hxx * gy - hyx * gx) / safe, 0.5 * np.sign(gy)
        )
        step[a : a + chunk, 1] = np.where(
            concave, -(hyy * gx - hyx * gy) / safe, 0.5 * np.sign(gx)
        )
    norm = np.hypot(step[:, 0], step[:, 1])
    # Never jump more than a pixel: far from the peak the quadratic model is wrong.
    step *= np.minimum(1.0, 1.0 / np.maximum(norm, 1e-300))[:, None]
    return step, norm, value, used


def refine_subpixel(
    image: np.ndarray,
    peaks: np.ndarray,
    dot_radius_px: float,
    pitch_px: float,
    iterations: int = 16,
    tolerance: float = 0.005,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel dot centres by maximising the continuous template correlation.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey image (dark dots), any real dtype (float32 frames are read as they are).
    peaks : ndarray of shape (K, 2)
        Starting points (row, col), within about a dot radius of the centres.
    dot_radius_px : float
        Dot radius in px.
    pitch_px : float
        Grid pitch in px (limits the template's reach).
    iterations : int
        Maximum Newton steps.
    tolerance : float
        A dot has converged when its last step is shorter than this (px).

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
    Each step solves ``K d = -g`` with the analytic gradient ``g`` and Hessian ``K`` of
    ``C(c) = -sum_p (I(p) - mean) H(p - c)`` over a window around ``c``, with the
    pixel-integrated template (see the module docstring). Newton converges
    quadratically: after a step of length s the error left is about s**2 / radius, so
    a last step under 0.005 px leaves ~1e-5 px. From a start within a few hundredths of
    a pixel (a tracked dot's prediction) one step is usually enough.
    """
    tpl = DotTemplate.for_dot(dot_radius_px, pitch_px)
    img = np.asarray(image)
    if img.dtype.kind != "f":
        img = img.astype(np.float64)
    start = np.asarray(peaks, dtype=np.float64).reshape(-1, 2)
    c = start.copy()
    offsets = _footprint(tpl)
    k = int(np.abs(offsets).max())
    m, n = img.shape
    # Off-image starts are out before rounding: a huge one would overflow the int indices.
    ok = (c[:, 0] >= 0) & (c[:, 0] <= m - 1) & (c[:, 1] >= 0) & (c[:, 1] <= n - 1)
    strength = np.zeros(len(c))
    converged = np.zeros(len(c), dtype=bool)
    active = ok.copy()
    # The Hessian only sets the speed of convergence, not where it stops (the gradient
    # does): after a short concave step it is kept, and the next step, usually the one
    # that confirms convergence, costs the gradient alone.
    hessian = np.full((len(c), 3), np.nan)
    for _ in range(iterations):
        base = np.round(np.where(ok[:, None], c, 0)).astype(int)
        inside = (base[:, 0] - k >= 0) & (base[:, 0] + k < m)
        inside &= (base[:, 1] - k >= 0) & (base[:, 1] + k < n)
        ok &= inside
        active &= ok
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        kept = np.isfinite(hessian[idx, 0])
        for sel, given in ((idx[~kept], None), (idx[kept], hessian[idx[kept]])):
            if len(sel) == 0:
                continue
            step, norm, st, used = _newton_step(img, c[sel], tpl, offsets, given)
            c[sel] += step
            if given is None:
                strength[sel] = st
                reuse = norm < _KEEP_HESSIAN_STEP
                hessian[sel[reuse]] = used[reuse]
            else:  # a long step: the kept Hessian no longer describes the peak
                hessian[sel[norm >= _KEEP_HESSIAN_STEP]] = np.nan
            done = norm < tolerance
            converged[sel] = done
            active[sel[done]] = False
    energy = np.sum(tpl.values(np.sum(offsets**2, axis=1).astype(float))[0] ** 2)
    ok &= converged & (np.hypot(*(c - start).T) <= max(dot_radius_px, 1.0))
    c[~ok] = np.nan
    return c, ok, strength / energy
