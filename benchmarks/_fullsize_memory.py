"""The memory run of ``bench_fullsize.py``: the pipeline over many frames, its peak RSS.

Run in a fresh process (``bench_fullsize.py --rss-run N``), so that the frames the parent
holds do not count.
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import Parameters, iter_analyze
from napari_paperstrain.engine.io import FrameSequence


def rss_run(n_frames: int, paths: list[Path], corners, res, dot_mm) -> dict:
    """The pipeline over ``n_frames`` DNG reads (back and forth), with its peak RSS."""
    order = list(range(len(paths))) + list(range(len(paths) - 2, 0, -1))
    seq = [paths[order[i % len(order)]] for i in range(n_frames)]
    params = Parameters(res_px_per_mm=res, dot_mm=dot_mm)
    samples = {}
    t = time.perf_counter()
    gen = iter_analyze(FrameSequence(seq, "linear"), corners, params)
    try:
        while True:
            done, _ = next(gen)
            if done in (1, 10, 50, 100, 200, 300, 400, n_frames):
                samples[done] = _rss_mb()
    except StopIteration as stop:
        analysis = stop.value
    peak = _peak_mb()
    wall = (time.perf_counter() - t) / n_frames
    lost = int((~analysis.valid).sum())
    return {
        "frames": n_frames,
        "peak_mb": peak,
        "rss_mb": samples,
        "s_per_frame": wall,
        "lost": lost,
    }


def _rss_mb(key: str = "VmRSS") -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(f"{key}:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _peak_mb() -> float:
    """This process's peak RSS, MB.

    VmHWM, not ``ru_maxrss``: Linux carries ``ru_maxrss`` across ``exec``, so a child
    started by this benchmark (whose parent holds a dozen frames) would report the
    parent's peak.
    """
    peak = _rss_mb("VmHWM")
    if np.isfinite(peak):
        return peak
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
