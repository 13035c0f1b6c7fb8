"""Seconds per frame of the IC-GN subset correlation on a full-size (26 MP) frame.

Usage: ``PYTHONPATH=src python benchmarks/bench_correlation_speed.py [--step N]``.

A 6 x 6 marker tile of paper at 174 px/mm is rendered by ``tests/_paper_render.py``
(undeformed and shifted by (1.3, -0.7) px), cut to whole pitches and repeated over a
6240 x 4160 frame, a marker per pitch: the kernel's work is that of a real frame of
the grid. Timed: the cubic B-spline prefilter of a frame (done once per frame), the
reference's (once per sequence), and the correlation of all markers from a guess 0.3 px
off and from one 0.02 px off (the dot's position, as the tracker seeds it).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _paper_render import Deformation, PaperScene, render, with_noise
from napari_paperstrain.engine.track._correlation import (
    correlate_subsets,
    gradient_coefficients,
    spline_coefficients,
    subset_geometry,
)

SHAPE = (4160, 6240)
RES = 174.0


def _tiled(frame: np.ndarray, first: np.ndarray, pitch: float) -> tuple[np.ndarray, float]:
    """``frame`` cut to whole pitches from ``first`` (row, col) and tiled over SHAPE."""
    n = 4
    side = int(round(n * pitch))
    r0, c0 = (np.round(first - 0.5 * pitch)).astype(int)
    tile = frame[r0 : r0 + side, c0 : c0 + side]
    reps = (SHAPE[0] // side + 1, SHAPE[1] // side + 1)
    return np.tile(tile, reps)[: SHAPE[0], : SHAPE[1]], side / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--step", type=int, default=None, help="subset sampling step (default: rule)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tol", type=float, default=1e-5, help="convergence tolerance, px")
    args = ap.parse_args()
    print(
        "# reproduce: PYTHONPATH=src python benchmarks/bench_correlation_speed.py "
        + " ".join(sys.argv[1:])
    )
    scene = with_noise(
        PaperScene(n_rows=6, n_cols=6, res_px_per_mm=RES, dot_mm=0.23, supersample=2, seed=4)
    )
    shift = np.array([1.3, -0.7])
    seq = render(scene, Deformation(shift=tuple(shift)), n_frames=2)
    first = seq.truth[0, 1, 1]
    ref, pitch = _tiled(seq.frames[0], first, scene.pitch_px)
    img, _ = _tiled(seq.frames[1], first, scene.pitch_px)
    half, step = subset_geometry(pitch)
    step = args.step or step
    # Markers: every tile node whose subset lies inside the frame.
    offset = first - (np.round(first - 0.5 * pitch)) + 0.0
    rr = np.arange(offset[0], SHAPE[0] - half - 3, pitch)
    cc = np.arange(offset[1], SHAPE[1] - half - 3, pitch)
    centres = np.stack(np.meshgrid(rr, cc, indexing="ij"), -1).reshape(-1, 2)
    centres = centres[(centres > half + 3).all(axis=1)]
    print(
        f"# frame {SHAPE[1]}x{SHAPE[0]} px, {len(centres)} markers, pitch {pitch:.1f} px, "
        f"subset {2 * half + 1} px every {step} px ({(2 * half // step + 1) ** 2} points)"
    )
    t = time.perf_counter()
    ref_coef = gradient_coefficients(ref, 0.7)
    raw_coef = spline_coefficients(ref)
    print(f"reference prefilters (once per sequence): {time.perf_counter() - t:.3f} s")
    kw = dict(
        reference_coeffs=ref_coef, raw_coeffs=raw_coef, subset_half=half, step=step, tol=args.tol
    )
    correlate_subsets(ref, img, centres[:4], initial_warps=np.tile(shift, (4, 1)), **kw)  # jit
    times_pre = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        img_coef = spline_coefficients(img)
        times_pre.append(time.perf_counter() - t)
    print(f"frame prefilter (once per frame): {min(times_pre):.3f} s")
    # 0.3 px off: a guess from the previous frame; 0.02 px: the dot's position, as the
    # tracker seeds it.
    for off in (0.3, 0.02):
        guess = np.tile(shift + off, (len(centres), 1))
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = correlate_subsets(
                ref, img, centres, initial_warps=guess, image_coeffs=img_coef, **kw
            )
            times.append(time.perf_counter() - t)
        err = res.positions - centres - shift
        print(
            f"guess {off} px off: correlation {min(times):.3f} s, converged "
            f"{res.converged.sum()}/{len(centres)}, iterations median "
            f"{np.median(res.iterations):.0f}, error std {np.nanstd(err, axis=0).round(4)} px"
        )


if __name__ == "__main__":
    main()
