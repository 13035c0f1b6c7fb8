"""The other locators of ``bench_fullsize.py``: trackpy.locate and a correlation method.

Both run on the ROI's bounding box grown by a pitch (the pixels the engine's first frame
searches), and are scored like the engine: the std over the markers of the displacement
error from frame 0, each marker taken as the nearest detection to its true centre.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree
from skimage.feature import match_template, peak_local_max


def roi_box(truth0: np.ndarray, pitch_px: float, shape: tuple[int, int]) -> tuple[int, ...]:
    """(row0, col0, row1, col1): the grid's bounding box grown by one pitch."""
    lo = np.maximum(np.floor(truth0.reshape(-1, 2).min(axis=0) - pitch_px), 0).astype(int)
    hi = np.minimum(np.ceil(truth0.reshape(-1, 2).max(axis=0) + pitch_px), shape).astype(int)
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def locate_trackpy(crop: np.ndarray, radius_px: float) -> np.ndarray:
    """trackpy.locate on dark dots (inverted image), feature diameter matched to the dot."""
    import trackpy

    trackpy.quiet()
    diameter = int(2 * np.ceil(radius_px + 2)) + 1
    engine = "python"
    try:
        import numba  # noqa: F401

        engine = "numba"
    except ImportError:
        pass
    found = trackpy.locate(1.0 - crop, diameter, preprocess=True, engine=engine)
    return found[["y", "x"]].to_numpy()


def locate_correlation(crop: np.ndarray, radius_px: float, pitch_px: float) -> np.ndarray:
    """Normalised cross-correlation with a dark soft disc, maxima, 3-point parabola fits."""
    half = int(np.ceil(1.6 * radius_px))
    v, u = np.mgrid[-half : half + 1, -half : half + 1]
    template = 1.0 - np.clip(radius_px + 0.5 - np.hypot(v, u), 0.0, 1.0)
    # float64: in float32 the local variance of flat paper cancels and gives NCC ~10.
    ncc = match_template(crop.astype(np.float64), template, pad_input=True)
    peaks = peak_local_max(ncc, min_distance=int(0.35 * pitch_px), threshold_abs=0.5)
    inner = (peaks > 0).all(axis=1) & (peaks < np.array(ncc.shape) - 1).all(axis=1)
    peaks = peaks[inner]
    r, c = peaks.T
    out = peaks.astype(float)
    for axis, (lo, hi) in enumerate((((r - 1, c), (r + 1, c)), ((r, c - 1), (r, c + 1)))):
        a, b, m = ncc[lo], ncc[hi], ncc[r, c]
        denom = a - 2 * m + b
        out[:, axis] += np.where(denom < 0, 0.5 * (a - b) / np.where(denom < 0, denom, 1), 0)
    return out


def score(located: list[np.ndarray], truth: np.ndarray) -> float:
    """Mean over frames of the std over markers of the displacement error (px)."""
    flat = truth.reshape(len(truth), -1, 2)
    found = np.stack([p[cKDTree(p).query(t)[1]] for p, t in zip(located, flat, strict=True)])
    err = (found - found[0]) - (flat - flat[0])
    return float(np.std(err[1:], axis=1).mean())


def run(frames, truth, radius_px, pitch_px):
    """{"trackpy.locate": (best s/frame, error px), "match_template + parabola": (...)}."""
    box = roi_box(truth[0], pitch_px, frames[0].shape)
    truth = truth - np.array(box[:2])
    methods = {
        "trackpy.locate": lambda crop: locate_trackpy(crop, radius_px),
        "match_template + parabola": lambda crop: locate_correlation(crop, radius_px, pitch_px),
    }
    out = {}
    for name, locate in methods.items():
        times, located = [], []
        for frame in frames:
            crop = np.asarray(frame[box[0] : box[2], box[1] : box[3]])
            t = time.perf_counter()
            located.append(locate(crop))
            times.append(time.perf_counter() - t)
        out[name] = (float(np.min(times)), score(located, truth[: len(frames)]))
    return out
