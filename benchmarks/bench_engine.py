"""Seconds per frame and markers per second of the engine, beside trackpy.locate.

Usage: ``python benchmarks/bench_engine.py [--frames N] [--res PX_PER_MM]``.

A generated textured dot-paper sequence (translation at an angle, known truth) is
tracked by the full pipeline; trackpy.locate (when installed) runs on the same frames
with a feature diameter matched to the dots. Both are scored on the std of the
displacement error over the markers, as Table 1 of the paper.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from napari_paperstrain.engine import Parameters, iter_analyze, synth


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--res", type=float, default=30.3)
    ap.add_argument("--rows", type=int, default=24)
    ap.add_argument("--cols", type=int, default=32)
    args = ap.parse_args()
    pitch = args.res
    shape = (int((args.rows + 2) * pitch), int((args.cols + 2) * pitch))
    spec = synth.PaperSpec(
        shape=shape,
        res_px_per_mm=args.res,
        dot_mm=0.25,
        n_rows=args.rows,
        n_cols=args.cols,
        texture=0.015,
        falloff=0.1,
        seed=9,
    )
    t = time.perf_counter()
    seq = synth.make_sequence(spec, synth.motion_series("translation_angle", args.frames, 6.0))
    print(
        f"rendered {args.frames} frames of {shape[1]}x{shape[0]} px, "
        f"{args.rows * args.cols} dots, in {time.perf_counter() - t:.1f} s"
    )
    params = Parameters(res_px_per_mm=spec.res_px_per_mm, dot_mm=spec.dot_mm)
    gen = iter_analyze(seq.frames, seq.corners, params)
    stamps = [time.perf_counter()]
    while True:
        try:
            next(gen)
            stamps.append(time.perf_counter())
        except StopIteration as stop:
            analysis = stop.value
            break
    per_frame = np.diff(stamps)
    track_s = float(np.median(per_frame[1:]))
    n = int(analysis.valid[1:].sum(axis=(1, 2)).mean())
    err = (analysis.positions - analysis.positions[0]) - (
        seq.true_positions - seq.true_positions[0]
    )
    ours = float(np.nanstd(err[1:], axis=(1, 2)).mean())
    print(f"{'method':28s} {'s/frame':>9s} {'markers/s':>10s} {'disp err std px':>16s}")
    print(f"{'paperstrain (first frame)':28s} {per_frame[0]:9.3f} {n / per_frame[0]:10.0f}")
    print(f"{'paperstrain (tracking)':28s} {track_s:9.3f} {n / track_s:10.0f} {ours:16.4f}")
    try:
        import trackpy
    except ImportError:
        print("trackpy not installed: pip install trackpy for the comparison")
        return
    trackpy.quiet()
    diameter = int(2 * np.ceil(spec.dot_radius_px + 2)) + 1
    times, located = [], []
    for frame in seq.frames:
        t = time.perf_counter()
        f = trackpy.locate(
            1.0 - frame, diameter, preprocess=True, engine="numba" if _has_numba() else "python"
        )
        times.append(time.perf_counter() - t)
        located.append(f[["y", "x"]].to_numpy())
    truth = seq.true_positions.reshape(len(seq.frames), -1, 2)
    idx = [cKDTree(p).query(tr)[1] for p, tr in zip(located, truth, strict=True)]
    tp = np.stack([p[i] for p, i in zip(located, idx, strict=True)])
    tp_err = (tp - tp[0]) - (truth - truth[0])
    tp_std = float(np.std(tp_err[1:], axis=1).mean())
    tp_s = float(np.median(times))
    print(f"{'trackpy.locate':28s} {tp_s:9.3f} {truth.shape[1] / tp_s:10.0f} {tp_std:16.4f}")
    print(
        f"speed ratio trackpy/paperstrain per tracked frame: {tp_s / track_s:.2f}; "
        f"error ratio trackpy/paperstrain: {tp_std / ours:.1f}"
    )


def _has_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


if __name__ == "__main__":
    main()
