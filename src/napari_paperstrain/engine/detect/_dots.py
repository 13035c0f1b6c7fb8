"""Dot detection: the eq. 3 filter, local maxima, and the sub-pixel centre of each dot.

Three stages of section 2.2 (together step 3 of docs/method.md, dots), each a function:

1. :func:`filter_dots` convolves the grey image with the zero-DC "dot" mask of eq. 3
   (:func:`dot_kernel`), so that every dark dot becomes a smooth bright peak and the
   paper's brightness and its slow variations vanish;
2. :func:`find_maxima` keeps the local maxima above a threshold
   (:func:`default_threshold` needs no tuning);
3. :func:`refine_subpixel` (in :mod:`._subpixel`) finds the centre of each dot to a few
   thousandths of a pixel.

Why not the paper's elliptic-paraboloid fit for stage 3: a paraboloid fitted to the 3x3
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
from numpy.lib.stride_tricks import sliding_window_view
from scipy.signal import fftconvolve
from skimage.feature import peak_local_max

from napari_paperstrain.engine.detect._subpixel import DotTemplate, refine_subpixel

__all__ = [
    "Detections",
    "DotTemplate",
    "default_threshold",
    "detect_dots",
    "dot_kernel",
    "filter_at",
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
        Positive in the dot, negative in the ring around it, summing to zero;
        ``K = ceil(dot_mm * res_px_per_mm)``.

    Raises
    ------
    ValueError
        If the dots are less than 1 px across (``dot_mm * res_px_per_mm < 1``).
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


def filter_at(image: np.ndarray, points: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """:func:`filter_dots` evaluated only at the integer pixels ``points``.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey image.
    points : ndarray of shape (K, 2), int
        (row, col) pixels.
    kernel : ndarray
        Mask from :func:`dot_kernel` (symmetric, so correlation and convolution agree).

    Returns
    -------
    response : ndarray of shape (K,)
        ``filter_dots(image, kernel)[points]``, with the same zero padding at the border.

    Notes
    -----
    A direct sum over one kernel window per point: for a few hundred points it costs a
    few million multiplications, where the FFT of the whole image costs ~20 times more
    at full size.
    """
    half = kernel.shape[0] // 2
    pts = np.asarray(points, dtype=np.intp).reshape(-1, 2)
    if len(pts) == 0:
        return np.zeros(0)
    m, n = image.shape
    lo, hi = pts.min(axis=0) - half, pts.max(axis=0) + half
    if lo.min() < 0 or hi[0] >= m or hi[1] >= n:
        image = np.pad(image, half)  # the zero padding of filter_dots at the border
        pts = pts + half
    # Windows copied row by row from a strided view: no per-pixel index arrays.
    windows = sliding_window_view(image, kernel.shape)[pts[:, 0] - half, pts[:, 1] - half]
    return -np.tensordot(windows, kernel.astype(windows.dtype), axes=2).astype(np.float64)


def default_threshold(response: np.ndarray, pitch_px: float) -> float:
    """A threshold on the filtered image that separates dots from paper texture.

    The number of printed dots in view is known from the pitch (one per pitch squared).
    The reference height is the median of that many highest maxima, which are dots
    even when fibres and dust add false maxima; the threshold is 40 % of it. Dots
    vary in print density by far less than that, while paper texture and most fibres
    give maxima well below it.

    Parameters
    ----------
    response : ndarray of shape (M, N)
        The dot filter's response (:func:`filter_dots`) over the ROI.
    pitch_px : float
        Grid pitch in px.

    Returns
    -------
    float
        The threshold; ``inf`` when the response has no local maximum.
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
    """Local maxima of ``response`` above ``threshold``: the candidate dots (Fig. 2e).

    :func:`skimage.feature.peak_local_max` with ``exclude_border=False``, so dots cut by
    the image edge still give a maximum (refinement rejects them later).

    Parameters
    ----------
    response : ndarray of shape (M, N)
        The dot-filtered image (:func:`filter_dots`), dots positive.
    threshold : float
        Keep maxima whose response exceeds this (``skimage``'s ``threshold_abs``); see
        :func:`default_threshold`. ``inf`` keeps none.
    min_distance : int
        Smallest separation of two maxima in px (values below 1 count as 1): of two
        maxima closer than this only the higher is kept.

    Returns
    -------
    ndarray of shape (K, 2), int
        The (row, col) pixel of each maximum, integer coordinates being pixel centres
        of ``response``, highest maximum first.
    """
    return peak_local_max(
        response,
        min_distance=max(1, int(min_distance)),
        threshold_abs=threshold,
        exclude_border=False,
    )


@dataclass(frozen=True)
class Detections:
    """Dots found in one image (or its ROI).

    Attributes
    ----------
    positions : ndarray of shape (K, 2)
        Sub-pixel (row, col) px of the full frame of every dot whose refinement succeeded.
    strength : ndarray of shape (K,)
        Their strengths (:func:`~.detect.refine_subpixel`).
    maxima : ndarray of shape (L, 2), int
        Every local maximum found (:func:`find_maxima`), full-frame (row, col) px.
    threshold : float
        The threshold used on the filtered image.
    """

    positions: np.ndarray
    strength: np.ndarray
    maxima: np.ndarray
    threshold: float


def detect_dots(
    image: np.ndarray,
    res_px_per_mm: float,
    dot_mm: float,
    *,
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
        RES (px/mm), dot diameter (mm) and grid pitch (mm).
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

    Raises
    ------
    ValueError
        If the dots are less than 1 px across (:func:`dot_kernel`).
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
    # Maxima closer than a dot diameter are one dot; farther, a fibre beside a small dot
    # must not hide the dot by suppressing its maximum (0.35 pitch did, for dots of 0.1).
    maxima = find_maxima(response, threshold, int(min(0.35 * pitch_px, max(2.0, 2.4 * radius))))
    positions, ok, strength = refine_subpixel(crop, maxima, radius, pitch_px)
    offset = np.array([r0, c0])
    return Detections(positions[ok] + offset, strength[ok], maxima + offset, float(threshold))
