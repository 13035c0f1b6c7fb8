"""The pipeline's tracking step at full size: :meth:`Tracker.step` and what it adds.

Used by ``bench_fullsize.py``. Three runs of the :class:`~.tracker.Tracker` over the same
frames, each step timed:

* every marker tracked and visible: the ``"fast"`` path;
* one marker reported missing in the first frame (never tracked) and one hidden from
  frame 1 on (lost for good): the ``"windows"`` path, from the frame of the loss on (a
  few seen markers lost at once are searched in windows, more go to the full search);
* the same with the fast path turned off: the full search every frame, which is what
  such a sequence cost before the windowed search.

Then the Tracker's own checks on one frame: :func:`~.quality.dot_asymmetry` (read in
windows around the dots), and :func:`~.registration.texture_similarity` given the whole
frame against the gathered version the Tracker calls (:mod:`~.track_fast`).
"""

from __future__ import annotations

import time

import numpy as np

import napari_paperstrain.engine.track._tracker as tracker_module
from napari_paperstrain.engine.track import (
    Tracker,
    dot_asymmetry,
    fit_affine,
    local_texture_similarity,
    texture_similarity,
)


def _tracker(first, frame0, pitch_mm, missing=None):
    valid = first.assignment.valid.copy()
    if missing is not None:
        valid[missing] = False  # as if the first frame had not found it
    return Tracker.from_first_frame(first, pitch_mm, frame0, valid)


def _run(frames, first, pitch_mm, missing=None) -> dict[str, float | str]:
    """Best seconds of one Tracker.step per path taken, and frame 1's seconds and path."""
    t = _tracker(first, frames[0], pitch_mm, missing)
    times: dict[str, list[float]] = {}
    for frame in frames[1:]:
        start = time.perf_counter()
        t.step(frame)
        times.setdefault(t.report.paths[-1], []).append(time.perf_counter() - start)
    out = {path: float(np.min(v)) for path, v in times.items()}
    # Frame 1 is where a marker hidden from frame 1 on is lost.
    out["frame 1"] = times[t.report.paths[1]][0]
    out["frame 1 path"] = t.report.paths[1]
    return out


def _hide(frames, centre, radius):
    """Cover the dot at ``centre`` with paper in frames 1..; returns what to restore."""
    r0, c0 = np.floor(np.asarray(centre) - radius - 2).astype(int)
    size = int(2 * radius + 5)
    yy, xx = np.mgrid[r0 : r0 + size, c0 : c0 + size]
    disc = np.hypot(yy - centre[0], xx - centre[1]) <= radius
    saved = []
    for frame in frames[1:]:
        window = frame[r0 : r0 + size, c0 : c0 + size]
        saved.append(window.copy())
        window[disc] = np.percentile(window, 95)  # the paper around the dot
    return r0, c0, size, saved


def tracker_rows(frames, first, pitch_mm) -> dict[str, float]:
    """Seconds per frame of Tracker.step on each path, and of its checks."""
    out = {}
    clean = _run(frames, first, pitch_mm)
    out["Tracker.step, all markers (fast)"] = clean.get("fast", np.nan)
    a = first.assignment
    n_rows, n_cols = a.valid.shape
    missing, lost = (1, 1), (n_rows // 2, n_cols // 2)
    pitch_px = first.res_px_per_mm * pitch_mm
    r0, c0, size, saved = _hide(frames, a.positions[lost], 0.32 * pitch_px)
    try:
        windows = _run(frames, first, pitch_mm, missing)
        out["Tracker.step, 1 missing + 1 lost (windows)"] = windows.get("windows", np.nan)
        out[f"  the frame of the loss ({windows['frame 1 path']})"] = windows["frame 1"]
        real = tracker_module.fast_match
        tracker_module.fast_match = lambda *args, **kwargs: None
        try:
            forced = _run(frames, first, pitch_mm, missing)
        finally:
            tracker_module.fast_match = real
        out["  same, fast path off (search)"] = forced.get("search", np.nan)
    finally:
        for frame, window in zip(frames[1:], saved, strict=True):
            frame[r0 : r0 + size, c0 : c0 + size] = window
    out.update(_checks(frames, first, pitch_mm))
    return out


def _best(fn, *args, repeat=3):
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - start)
    return best


def _checks(frames, first, pitch_mm) -> dict[str, float]:
    """The Tracker's per-frame checks, seconds."""
    t = _tracker(first, frames[0], pitch_mm)
    t.step(frames[1])
    pos = t.history[-1]
    strength = first.strength.ravel()
    radius = 0.5 * first.dot_mm * first.res_px_per_mm
    # The texture kept from frame 1, compared with frame 2 under the motion of a frame.
    motion = fit_affine(t.history[0], pos)
    tex = (t._texture_values, frames[2], t._texture_points, motion)
    return {
        "  dot asymmetry (windows)": _best(dot_asymmetry, frames[1], pos, radius, strength),
        "  texture similarity, whole frame": _best(texture_similarity, *tex),
        "  texture similarity, gathered (used)": _best(local_texture_similarity, *tex),
    }
