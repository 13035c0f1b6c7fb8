"""Grid pitch, resolution (RES) and printed dot size, measured from one image of the grid.

The method (Pełczyński, Szewczyk & Bieńkowska, section 2.2) needs ``RES`` in px/mm to size
the eq. 3 dot filter and to turn pixels into millimetres (eqs. 1, 4); here it is measured
from the printed grid itself, whose pitch is known in millimetres.  A lattice of dots is a
lattice of peaks in the Fourier plane whatever the rotation and the dot size, so the
lattice comes from the power spectrum; the dots found with it then give the mean pitch
(which perspective makes vary) and the dot diameter.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sfft
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

__all__ = ["NO_GRID_MESSAGE", "estimate_dot_diameter", "estimate_pitch", "estimate_resolution"]

#: The error when the image (or the ROI) shows no periodic dot grid to measure.
NO_GRID_MESSAGE = (
    "no periodic dot grid found in the image (or inside the ROI); "
    "check that the printed grid is visible and in focus"
)
_MIN_PITCH, _MAX_PITCH = 3.5, 260.0  # px; 5 to 200 px with headroom
# Peak power over the geometric mean of its frequency ring.  White noise exceeds 50 with a
# probability of ~1e-12 per bin; a printed grid gives 1e2 to 1e7.
_SIGNIFICANCE = 50.0
# 3 x 3 quadratic Savitzky-Golay smoothing: the darkest value of a small dot without bias
_SAVGOL = np.array([[-1, 2, -1], [2, 5, 2], [-1, 2, -1]], np.float32) / 9
_MAX_CELLS = 30  # dots are measured in a central window of at most 30 x 30 pitches


def _crop(image: NDArray, mask: NDArray | None) -> tuple[NDArray, NDArray]:
    """The bounding box of the ROI: image (float32) and mask."""
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image must be a 2-D grey image, got shape {img.shape}")
    m = np.ones(img.shape, bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != img.shape:
        raise ValueError(f"mask shape {m.shape} differs from image shape {img.shape}")
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if rows.size == 0:
        raise ValueError(NO_GRID_MESSAGE)
    box = np.s_[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    img, m = img[box].astype(np.float32), m[box]
    inside = img[m]
    if inside.size < 64 or not np.isfinite(inside).all() or np.ptp(inside) <= 0:
        raise ValueError(NO_GRID_MESSAGE)
    return img, m


def _prepared(img: NDArray, m: NDArray) -> NDArray:
    """Detrended, apodised ROI: neither illumination fall-off nor the ROI edge makes peaks."""
    M, N = img.shape
    step = max(1, int(np.sqrt(m.sum() / 2e4)))
    yy, xx = np.nonzero(m[::step, ::step])
    y, x = yy * step / M - 0.5, xx * step / N - 0.5
    design = np.stack([np.ones_like(y), y, x, y * y, x * y, x * x], axis=1)
    c = np.linalg.lstsq(design, img[yy * step, xx * step].astype(float), rcond=None)[0]
    c = c.astype(np.float32)  # float64 coefficients would promote the whole image
    ry = (np.arange(M) / M - 0.5).astype(np.float32)[:, None]
    rx = (np.arange(N) / N - 0.5).astype(np.float32)[None, :]
    out = img - (c[0] + c[1] * ry + c[3] * ry * ry) - ((c[2] + c[4] * ry) * rx + c[5] * rx * rx)
    if m.all():
        return out * np.outer(np.hanning(M), np.hanning(N)).astype(np.float32)
    step = max(1, int(np.sqrt(m.size / 1e6)))  # the EDT of a huge ROI is slow
    d = ndi.distance_transform_edt(np.pad(m[::step, ::step], 1))[1:-1, 1:-1] * step
    d = ndi.zoom(d, (M / d.shape[0], N / d.shape[1]), order=1)[:M, :N] if step > 1 else d
    taper = np.clip(d / (0.6 * d.max() + 1e-9), 0.0, 1.0)
    return out * (np.sin(0.5 * np.pi * taper) ** 2 * m).astype(np.float32)


class _Spectrum:
    """Half-plane power spectrum with its ring-normalised significance map ``ratio``."""

    def __init__(self, data: NDArray, f_low: float) -> None:
        self.shape = M, N = data.shape
        self.f_low = f_low
        half = sfft.rfft2(data, workers=-1)
        power = half.real**2 + half.imag**2
        fy = sfft.fftfreq(M).astype(np.float32)[:, None]
        fx = (np.arange(N // 2 + 1) / N).astype(np.float32)[None, :]
        self.radius = np.sqrt(fy * fy + fx * fx)
        ring = (self.radius * min(M, N) + 0.5).astype(np.intp).ravel()
        logp = np.log(power + np.float32(1e-30)).ravel()
        # geometric mean per ring: robust to the few lattice peaks that share the ring
        mean_log = np.bincount(ring, logp) / np.maximum(np.bincount(ring), 1)
        floor = np.exp(mean_log).astype(np.float32)[ring].reshape(power.shape)
        # window leakage of a steep (blurred-texture) spectrum makes ridges far above the ring
        # mean but 1e-10 below the content: a grid's peaks are well above 1e-8 of it
        floor = np.maximum(floor, 1e-8 * power[self.radius >= f_low].max())
        self.ratio = power / np.maximum(floor, np.float32(1e-30))
        self.bin = 1.0 / min(M, N)

    def snap(self, f0: NDArray, radius: float) -> tuple[NDArray, float]:
        """The most significant bin within ``radius`` (cycles/px) of ``f0``, and its ratio."""
        M, N = self.shape
        ky = round(f0[0] * M) + np.arange(-1 - int(radius * M), 2 + int(radius * M))[:, None]
        kx = round(f0[1] * N) + np.arange(-1 - int(radius * N), 2 + int(radius * N))
        ky, kx = np.broadcast_arrays(ky, kx)
        score = self.ratio[np.where(kx < 0, -ky, ky) % M, np.abs(kx)]  # mirrored half plane
        score = np.where(np.hypot(ky / M - f0[0], kx / N - f0[1]) <= radius, score, 0)
        iy, ix = np.unravel_index(np.argmax(score), score.shape)
        return np.array([ky[iy, ix] / M, kx[iy, ix] / N]), float(score[iy, ix])


def _gauss_reduce(b1: NDArray, b2: NDArray) -> NDArray:
    """Lagrange-Gauss reduction: the two shortest vectors of the lattice of b1, b2."""
    for _ in range(50):
        if b1 @ b1 > b2 @ b2:
            b1, b2 = b2, b1
        mu = np.rint((b1 @ b2) / (b1 @ b1))
        if mu == 0:
            break
        b2 = b2 - mu * b1
    return np.stack([b1, b2])


def _parabolic(v: NDArray, i: int) -> float:
    den = v[i - 1] - 2 * v[i] + v[i + 1]
    return 0.0 if den >= 0 else float(np.clip(0.5 * (v[i - 1] - v[i + 1]) / den, -0.5, 0.5))


def _coarse_lattice(spec: _Spectrum, support: tuple[int, int]) -> NDArray:
    """Real-space basis (rows a1, a2, px) from the autocorrelation of the significant peaks.

    Log-weighted, every harmonic is in phase at the lattice vectors, which come out near
    the central value however the power is shared between harmonics, while a half-pitch
    or half-diagonal shift gets only the even harmonics and stays low.  So neither the 2nd
    harmonic nor a diagonal is taken for the fundamental, which may itself be weak.
    """
    keep = (spec.radius >= spec.f_low) & (spec.radius <= 1 / _MIN_PITCH)
    weight = np.log(np.maximum(spec.ratio / _SIGNIFICANCE, 1)) * keep
    if (weight > 0).sum() < 2:
        raise ValueError(NO_GRID_MESSAGE)
    M, N = spec.shape
    acf = sfft.irfft2(weight, s=(M, N), workers=-1)
    size = int(min(_MAX_PITCH, 0.45 * min(support))) + 2
    off = np.arange(-size, size + 1)
    acf = acf[np.ix_(off % M, off % N)] / acf[0, 0]
    dy, dx = off[:, None], off[None, :]
    r = np.hypot(dy, dx)
    region = (r >= 0.9 * _MIN_PITCH) & (r <= size - 2) & ((dx > 0) | ((dx == 0) & (dy > 0)))
    # Relative to the strongest peak: on a narrow ROI (a few pitches across) the peaks of
    # the short direction are broad, and their harmonics add up to well below 1.
    level = 0.5 * acf[region].max()
    iy, ix = np.nonzero(region & (acf > level) & (acf == ndi.maximum_filter(acf, 3)))
    order = np.argsort(r[iy, ix])
    sub = [[_parabolic(acf[:, x], y), _parabolic(acf[y], x)] for y, x in zip(iy, ix, strict=True)]
    vec = (np.stack([off[iy], off[ix]], axis=1) + np.reshape(sub, (-1, 2)))[order]
    if len(vec) < 2:
        raise ValueError(NO_GRID_MESSAGE)
    sine = np.abs(vec[:, 0] * vec[0, 1] - vec[:, 1] * vec[0, 0]) / np.hypot(*vec.T)
    sine /= np.hypot(*vec[0])
    if not (sine > 0.5).any():
        raise ValueError(NO_GRID_MESSAGE)
    return _gauss_reduce(vec[0], vec[np.argmax(sine > 0.5)])


def _refine(data: NDArray, f0: NDArray, half_bins: float = 2.0, n: int = 17) -> NDArray:
    """Sub-bin peak position: zoomed DFT around ``f0``, centroid above half maximum."""
    M, N = data.shape
    f = np.asarray(f0, float)
    for _ in range(3):
        fy = f[0] + np.linspace(-half_bins, half_bins, n) / M
        fx = f[1] + np.linspace(-half_bins, half_bins, n) / N
        ay, ax = 2 * np.pi * np.outer(fy, np.arange(M)), 2 * np.pi * np.outer(fx, np.arange(N))
        ca, sa = np.cos(ay).astype(np.float32) @ data, np.sin(ay).astype(np.float32) @ data
        cx, sx = np.cos(ax).astype(np.float32).T, np.sin(ax).astype(np.float32).T
        power = (ca @ cx - sa @ sx).astype(float) ** 2 + (ca @ sx + sa @ cx).astype(float) ** 2
        iy, ix = np.unravel_index(np.argmax(power), power.shape)
        lab = ndi.label(power > 0.5 * power[iy, ix])[0]
        peak = lab == lab[iy, ix]
        w = np.where(peak, power - 0.5 * power[iy, ix], 0.0)
        f = np.array([w.sum(1) @ fy, w.sum(0) @ fx]) / w.sum()
        if not (peak[0].any() or peak[-1].any() or peak[:, 0].any() or peak[:, -1].any()):
            break  # the whole peak was inside the zoom window
    return f


def _lattice(img: NDArray, m: NDArray) -> NDArray:
    """Real-space lattice vectors (rows a1, a2, px), area-weighted over the ROI."""
    data = _prepared(img, m)
    shape = [sfft.next_fast_len(s, real=True) for s in data.shape]
    pad = [(0, shape[0] - data.shape[0]), (0, shape[1] - data.shape[1])]
    spec = _Spectrum(np.pad(data, pad), 3.0 / min(img.shape))
    kmat = np.linalg.inv(_coarse_lattice(spec, img.shape)).T
    # refine the fundamentals and the strongest low harmonics and fit the basis to them,
    # weighted by significance: a harmonic of order n pins the basis n times more tightly
    nm = np.array([(a, b) for a in range(4) for b in range(-3, 4) if a > 0 or b > 0], float)
    norm = np.hypot(*(nm @ kmat).T)
    nm = nm[(norm >= 2 * spec.bin) & (norm <= 1 / _MIN_PITCH)]
    snapped = [spec.snap(f, 0.06 * np.hypot(*f) + 1.5 * spec.bin) for f in nm @ kmat]
    sig = np.array([s for _, s in snapped])
    top = [i for i in np.argsort(sig)[::-1][:4] if sig[i] > _SIGNIFICANCE]
    if len(top) < 2 or np.linalg.matrix_rank(nm[top]) < 2:
        raise ValueError(NO_GRID_MESSAGE)
    fine = np.array([_refine(data, snapped[i][0]) for i in top])
    w = np.sqrt(sig[top])[:, None]
    return np.linalg.inv(np.linalg.lstsq(nm[top] * w, fine * w, rcond=None)[0]).T


def _dots(img: NDArray, m: NDArray, pitch: float) -> tuple[NDArray, NDArray]:
    """Dot centres (K, 2) and half-contrast equivalent diameters (K,) in a central window.

    Each dot is measured against its own paper level (median of a ring at 0.45-0.55 pitch)
    and its own darkest value, so fall-off and uneven toner do not matter; its area at half
    contrast counts edge pixels fractionally (linear ramp), which keeps small dots unbiased.
    """
    half = int(_MAX_CELLS * pitch / 2)
    cy, cx = (int(m.sum(k) @ np.arange(m.shape[1 - k]) / m.sum()) for k in (1, 0))
    box = np.s_[max(cy - half, 0) : cy + half, max(cx - half, 0) : cx + half]
    img, m, origin = img[box], m[box], np.array([max(cy - half, 0), max(cx - half, 0)])
    scale = max(1, int(pitch // 32))  # 32 px per pitch still resolve 0.1-pitch dots
    if scale > 1:
        M, N = (np.array(img.shape) // scale) * scale
        img = img[:M, :N].reshape(M // scale, scale, N // scale, scale).mean(axis=(1, 3))
        m = m[:M, :N].reshape(M // scale, scale, N // scale, scale).all(axis=(1, 3))
        origin, pitch = origin + (scale - 1) / 2, pitch / scale
    ring = (0.45 * pitch, max(0.55 * pitch, 0.45 * pitch + 1.0))  # >= 1 px wide
    h = int(np.ceil(ring[1])) + 1
    fine = ndi.convolve(img, _SAVGOL, mode="nearest")  # keeps peaks, unlike a Gaussian
    smooth = ndi.gaussian_filter(img, max(0.5, 0.1 * pitch))
    size = 2 * int(pitch / 2) + 1
    paper = ndi.uniform_filter(ndi.maximum_filter(smooth, size), size)
    dark = 1 - smooth / np.maximum(paper, 1e-6)
    valid = ndi.minimum_filter(np.pad(m, 1).view(np.uint8), 2 * h + 1)[1:-1, 1:-1] > 0
    peaks = (dark == ndi.maximum_filter(dark, 2 * int(0.35 * pitch) + 1)) & valid
    if peaks.sum() < 2:
        raise ValueError(NO_GRID_MESSAGE)
    pos = np.argwhere(peaks)
    depth = dark[peaks]
    expected = max(1, int(m.sum() / pitch**2))
    pos = pos[depth > 0.5 * np.median(np.sort(depth)[::-1][:expected])]
    off = np.arange(-h, h + 1)
    r = np.hypot(off[:, None], off[None, :])
    rows, cols = pos[:, 0, None, None] + off[:, None], pos[:, 1, None, None] + off[None, :]
    patch = img[rows, cols]
    level = np.median(patch[:, (r >= ring[0]) & (r <= ring[1])], axis=1)[:, None, None]
    low = fine[rows, cols][:, r < ring[0]].min(axis=1)[:, None, None]
    q = (level - patch) / np.maximum(level - low, 1e-6)
    grad = np.hypot(*np.gradient(q, axis=(1, 2)))
    cover = np.clip(0.5 + (q - 0.5) / np.maximum(grad, 1e-6), 0, 1) * (r < ring[0])
    area = cover.sum(axis=(1, 2))
    keep = (area > 0) & (level > low).ravel()
    centre = np.stack([(cover * off[:, None]).sum((1, 2)), (cover * off).sum((1, 2))], 1)
    centre = origin + scale * (pos + centre / np.maximum(area, 1e-9)[:, None])
    return centre[keep], 2 * scale * np.sqrt(area[keep] / np.pi)


def _mean_steps(centres: NDArray, amat: NDArray) -> NDArray | None:
    """Mean step between neighbouring dots along each lattice vector, or None if unclear.

    Only dots with at least three of their four neighbours near +-a1, +-a2 count (a grid
    dot has them, a speck of dirt or texture seldom does), and only if they are at least
    half of the dots found; otherwise the ROI holds more than the grid.
    """
    if len(centres) < 9:
        return None
    near = cKDTree(centres).query(centres, k=9)[1][:, 1:]
    step = centres[near] - centres[:, None]
    rows = np.arange(len(centres))
    hits = []
    for a in (amat[0], amat[1], -amat[0], -amat[1]):
        miss = np.hypot(*(step - a).transpose(2, 0, 1))
        j = np.argmin(miss, axis=1)
        hits.append(np.where(miss[rows, j] < 0.35 * np.hypot(*a), near[rows, j], -1))
    hits = np.array(hits)
    good = (hits >= 0).sum(axis=0) >= 3
    if good.mean() < 0.5:
        return None
    out = []
    for h, back in ((hits[0], hits[2]), (hits[1], hits[3])):
        pair = good & (h >= 0)  # and mutual: a speck beside a dot is nobody's neighbour
        pair[pair] = good[h[pair]] & (back[h[pair]] == rows[pair])
        if pair.sum() < 6:
            return None
        out.append(np.hypot(*(centres[h[pair]] - centres[pair]).T).mean())
    return np.array(out)


def estimate_pitch(image: NDArray, mask: NDArray | None = None) -> tuple[float, float]:
    """Grid pitch (px) and orientation (degrees) of a printed dot grid.

    Parameters
    ----------
    image : ndarray, shape (M, N)
        Grey image, bright paper with dark dots.
    mask : ndarray of bool, shape (M, N), optional
        Region of interest; give one when the grid covers only part of the image.

    Returns
    -------
    pitch_px : float
        Mean length of the two lattice vectors, in px: the mean step between neighbouring
        dots along each (which perspective makes vary), or, when the dots cannot be paired
        reliably, the mean length of the spectral lattice vectors.
    angle_deg : float
        Angle of the grid's row direction from the image column axis, in (-45, 45].  The
        row direction is ``(sin a, cos a)`` in (row, col): positive angles turn the rows
        clockwise as displayed (rows grow downwards).

    Raises
    ------
    ValueError
        If no significant 2-D lattice of spectral peaks is found.

    Notes
    -----
    The ROI is detrended and apodised; its power spectrum over the geometric mean of each
    frequency ring keeps the peaks above 50 (1/260 to 1/3.5 cycles/px), whose
    autocorrelation gives the lattice, refined on the fundamentals and low harmonics by
    zoomed DFTs.  That lattice weights the ROI by area (under perspective the larger cells
    count more), so the pitch is the mean step between neighbouring dots found with it,
    unless fewer than half of the dots (in a central window of at most 30 x 30 pitches)
    have three of their four neighbours.  The grid must span about four pitches or more.

    References
    ----------
    Pełczyński, Szewczyk & Bieńkowska, section 2.2 (RES in eqs. 1 and 3).
    """
    img, m = _crop(image, mask)
    amat = _lattice(img, m)
    lengths = np.hypot(*amat.T)
    try:
        steps = _mean_steps(_dots(img, m, lengths.mean())[0], amat)
    except ValueError:
        steps = None
    # perspective moves the area-weighted spectral pitch by a few % from the per-dot mean;
    # a larger gap means the dots found are not the grid's
    if steps is not None and np.all(np.abs(steps / lengths - 1) < 0.15):
        lengths = steps
    angles = (np.degrees(np.arctan2(amat[:, 0], amat[:, 1])) + 90.0) % 180.0 - 90.0
    angle = angles[np.argmin(np.abs(angles))]
    return float(lengths.mean()), float(45.0 - (45.0 - angle) % 90.0)


def estimate_resolution(
    image: NDArray, pitch_mm: float = 1.0, mask: NDArray | None = None
) -> float:
    """Image resolution ``RES`` in px/mm: the measured grid pitch over its printed pitch.

    Parameters
    ----------
    image : ndarray, shape (M, N)
        Grey image of the printed grid.
    pitch_mm : float
        Printed grid pitch in mm (1 mm in the method).
    mask : ndarray of bool, shape (M, N), optional
        Region of interest.

    Returns
    -------
    float
        ``RES = pitch_px / pitch_mm``, the mean of eq. 1's RES_x and RES_y.
    """
    if not pitch_mm > 0:
        raise ValueError(f"pitch_mm must be positive, got {pitch_mm}")
    return estimate_pitch(image, mask)[0] / pitch_mm


def estimate_dot_diameter(image: NDArray, pitch_px: float, mask: NDArray | None = None) -> float:
    """Diameter (px) of the printed dots: the median equivalent diameter at half contrast.

    Parameters
    ----------
    image : ndarray, shape (M, N)
        Grey image, bright paper with dark dots.
    pitch_px : float
        Grid pitch in px, e.g. from :func:`estimate_pitch`.
    mask : ndarray of bool, shape (M, N), optional
        Region of interest.

    Returns
    -------
    float
        Diameter of the disc with the area that is darker than half-way between the paper
        around the dot and its darkest point; median over the dots.

    Raises
    ------
    ValueError
        ``pitch_px`` below 3.5 px, an image not 2-D or a mask of another shape, or fewer
        than 3 dots of a plausible size (0.05 to 0.8 pitch) found (no grid).

    Notes
    -----
    Dots are the local maxima of the smoothed darkness reaching half the typical depth,
    inside the ROI eroded by about half a pitch, in a central window of at most 30 x 30
    pitches.  Blur widens the half-contrast disc of dots narrower than about twice the
    blur (~3 px in a sharp photo).
    """
    if not pitch_px >= _MIN_PITCH:
        raise ValueError(f"pitch_px must be at least {_MIN_PITCH}, got {pitch_px}")
    img, m = _crop(image, mask)
    diam = _dots(img, m, float(pitch_px))[1]
    diam = diam[(diam >= 0.05 * pitch_px) & (diam <= 0.8 * pitch_px)]
    if diam.size < 3:
        raise ValueError(NO_GRID_MESSAGE)
    return float(np.median(diam))
