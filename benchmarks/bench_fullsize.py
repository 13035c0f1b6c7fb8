"""Full-size speed (issue 7): RAW decode, grey conversion and each engine step per frame.

Usage: ``python benchmarks/bench_fullsize.py [--frames 6] [--compare 3] [--rss-frames 500]``.

* Decode: rawpy alone on every RAW file of ``../shared/data/raw`` and on a generated
  6240 x 4160 DNG: unpack (reading the photosites: the floor), LibRaw's linear demosaic
  (the ``"linear"`` route's decode), the RGB-to-grey conversion, the 2x2 binning of
  the ``"bayer2x2"`` route and the grey straight from the mosaic of the ``"mosaic"``
  route. Best of three.
* Analysis: a generated tensile test at 174 px/mm (14 x 30 dots, 6240 x 4160 px,
  :mod:`_fullsize_data`), each step timed on its own (median over the tracked frames),
  for both RAW routes, with the displacement error against the exact centres; then the
  whole pipeline end to end over the DNG files (decoding in its prefetch thread).
* trackpy.locate and a correlation locator on the same frames (:mod:`_fullsize_rivals`).
* Memory: a ``--rss-frames`` run of the pipeline in a fresh process over the DNG files
  read back and forth, with its peak RSS (``--rss-frames 0`` skips it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rawpy

sys.path.insert(0, str(Path(__file__).parent))

import _fullsize_data
import _fullsize_memory
import _fullsize_rivals
import _fullsize_tracker

import napari_paperstrain.engine.io._bayer as _bayer
import napari_paperstrain.engine.io._decode as _decode
from napari_paperstrain.engine import Parameters, iter_analyze, measure, setup_first_frame
from napari_paperstrain.engine.detect import (
    dot_kernel,
    filter_at,
    filter_dots,
    find_maxima,
    refine_subpixel,
)
from napari_paperstrain.engine.io import FrameSequence, read_frame
from napari_paperstrain.engine.track import Tracker, match_frame, refine_confirmed

# The pipeline's per-frame tracking, as iter_analyze runs it.
STEP = "Tracker.step, all markers (fast)"
LOST = "Tracker.step, 1 missing + 1 lost (windows)"
RAW_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "raw"


def _clock(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t, out


def decode_row(path: Path, repeat: int = 3) -> dict:
    """Best-of-``repeat`` seconds of each RAW stage for one file."""
    best: dict[str, float] = {}
    for _ in range(repeat):
        t0 = time.perf_counter()
        with rawpy.imread(os.fspath(path)) as raw:
            raw.raw_image_visible  # noqa: B018 -- unpacks the photosites
            t1 = time.perf_counter()
            _bayer.bin_bayer(raw, path)
            t2 = time.perf_counter()
            _bayer.mosaic_grey(raw, path)
            t_mosaic = time.perf_counter() - t2
            t2 = time.perf_counter()
            rgb = raw.postprocess(**_decode._LINEAR_RAW)
        # Closing LibRaw (freeing its buffers) is part of reading the frame.
        t3 = time.perf_counter()
        _decode._rgb16_to_grey(rgb)
        t4 = time.perf_counter()
        stages = {"unpack": t1 - t0, "linear": t1 - t0 + t3 - t2, "grey": t4 - t3}
        stages["bin"] = t2 - t1 - t_mosaic
        stages["mosaic"] = t_mosaic
        for k, v in stages.items():
            best[k] = min(best.get(k, np.inf), v)
    best["mp"] = rgb.shape[0] * rgb.shape[1] / 1e6
    best["shape"] = f"{rgb.shape[1]}x{rgb.shape[0]}"
    return best


def engine_steps(frames, corners, truth, res, dot_mm) -> dict:
    """Each engine step on its own, per frame, and the displacement error (px)."""
    params = Parameters(res_px_per_mm=res, dot_mm=dot_mm)
    pitch, radius = res * params.pitch_mm, 0.5 * dot_mm * res
    kernel = dot_kernel(res, dot_mm)
    t_first, first = _clock(setup_first_frame, frames[0], corners, params)
    n = len(frames)
    positions = np.full((n, *first.assignment.valid.shape, 2), np.nan)
    positions[0] = first.assignment.positions
    valid = np.zeros(positions.shape[:-1], bool)
    valid[0] = first.assignment.valid
    strength = np.zeros(valid.shape)
    strength[0] = first.strength
    tracker = Tracker.from_first_frame(first, params.pitch_mm, frames[0])
    reference = (first.strength.ravel(), first.threshold)
    steps: dict[str, list[float]] = {}
    for i in range(1, n):
        frame = frames[i]
        t, pred = _clock(tracker.predict)
        steps.setdefault("predict", []).append(t)
        t, (pos, _, _) = _clock(refine_subpixel, frame, pred, radius, pitch)
        steps.setdefault("sub-pixel (from prediction)", []).append(t)
        t, _ = _clock(filter_at, frame, np.round(np.nan_to_num(pos)).astype(int), kernel)
        steps.setdefault("filter at the nodes", []).append(t)
        t, _ = _clock(refine_confirmed, frame, pred, *reference, res, dot_mm, params.pitch_mm)
        steps.setdefault("refine_confirmed (all of the above)", []).append(t)
        # The full search, as every frame needed before: filter the ROI, maxima, refine.
        box = (np.floor(pred.min(0)) - kernel.shape[0] - pitch).astype(int)
        hi = (np.ceil(pred.max(0)) + kernel.shape[0] + pitch).astype(int)
        crop = frame[max(box[0], 0) : hi[0], max(box[1], 0) : hi[1]]
        t, response = _clock(filter_dots, crop, kernel)
        steps.setdefault("search: filter ROI (FFT)", []).append(t)
        t, maxima = _clock(find_maxima, response, first.threshold, int(0.35 * pitch))
        steps.setdefault("search: maxima", []).append(t)
        t, _ = _clock(refine_subpixel, crop, maxima, radius, pitch)
        steps.setdefault("search: sub-pixel (from maxima)", []).append(t)
        t, _ = _clock(
            match_frame,
            frame,
            pred,
            res,
            dot_mm,
            params.pitch_mm,
            first.threshold,
            None,
            False,
            tracker.shape,
        )
        steps.setdefault("search: match_frame total", []).append(t)
        positions[i], valid[i], strength[i] = tracker.step(frame)
    fallbacks = tracker.report.paths.count("search")
    t_strain, _ = _clock(measure, positions, valid, strength, first, params)
    # Best of the tracked frames, like the decode's best of three: on a shared machine the
    # other users only ever add time.
    out = {k: float(np.min(v)) for k, v in steps.items()}
    out["first frame (once)"] = t_first
    out["strain (per frame)"] = t_strain / n
    out["fallbacks"] = fallbacks
    err = (positions - positions[0]) - (truth - truth[0])
    out["error_px"] = float(np.nanstd(err[1:], axis=(1, 2)).mean())
    out["errors"] = np.nanstd(err, axis=(1, 2))  # per frame, for the comparison
    out["lost"] = int((~valid).sum())
    # The pipeline's tracking step (the Tracker: fast path plus its checks).
    out.update(_fullsize_tracker.tracker_rows(frames, first, params.pitch_mm))
    return out


def read_alone(paths, route) -> float:
    """Best seconds of :func:`read_frame` (decode, grey, checks) over the DNG files."""
    return min(_clock(read_frame, p, route)[0] for p in paths)


def end_to_end(paths, route, corners, res, dot_mm) -> float:
    """Median wall seconds per tracked frame of ``iter_analyze`` reading the DNG files."""
    params = Parameters(res_px_per_mm=res, dot_mm=dot_mm)
    gen = iter_analyze(FrameSequence(paths, route), corners, params)
    stamps = []
    try:
        while True:
            next(gen)
            stamps.append(time.perf_counter())
    except StopIteration:
        pass
    return float(np.median(np.diff(stamps)))


def mosaic_route(
    seq, linear: dict, full: dict, linear_read: float, linear_wall: float
) -> tuple[float, float]:
    """The ``"mosaic"`` route beside the linear one: same frames, same tracking, faster read."""
    spec = seq.spec
    res, dot = spec.res_px_per_mm, spec.dot_mm
    frames = [read_frame(p, "mosaic") for p in seq.paths]
    reference = [read_frame(p) for p in seq.paths[:2]]
    pairs = zip(frames[:2], reference, strict=True)
    diff = max(float(np.abs(a - b)[1:-1, 1:-1].max()) for a, b in pairs)
    del reference
    steps = engine_steps(frames, seq.corners, seq.truth, res, dot)
    del frames
    after = full["mosaic"] + steps[STEP] + steps["strain (per frame)"]
    read = read_alone(seq.paths, "mosaic")
    wall = end_to_end(seq.paths, "mosaic", seq.corners, res, dot)
    print('\nRoute "mosaic" (full res: the linear route\'s filter applied to the Bayer mosaic)')
    print(f"{'':34s} {'mosaic':>18s} {'linear':>16s}")
    rows = [
        ("rawpy decode (unpack / + demosaic)", full["unpack"], full["linear"], "3f"),
        ("grey from the mosaic / from RGB", full["mosaic"], full["grey"], "3f"),
        ("Tracker.step, all markers (fast)", steps[STEP], linear[STEP], "3f"),
        ("read_frame alone (decode+grey)", read, linear_read, "3f"),
        ("end to end wall s/frame (prefetch)", wall, linear_wall, "3f"),
        ("displacement error std, px", steps["error_px"], linear["error_px"], "4f"),
    ]
    for label, a, b, f in rows:
        print(f"{label:34s} {a:18.{f}} {b:16.{f}}")
    print(f"{'analysis after unpack, and ratio':34s} {after:10.3f} {after / full['unpack']:7.2f}")
    print(f"{'max |mosaic - linear| grey, inside':34s} {diff:18.1e}")
    return read, wall


def balanced_route(seq, mosaic_read: float, mosaic_wall: float) -> None:
    """The ``"balanced"`` route (the default ``"auto"`` on Bayer RAW) beside the mosaic."""
    res, dot = seq.spec.res_px_per_mm, seq.spec.dot_mm
    frames = [read_frame(p, "balanced") for p in seq.paths]
    steps = engine_steps(frames, seq.corners, seq.truth, res, dot)
    del frames
    read = read_alone(seq.paths, "balanced")
    wall = end_to_end(seq.paths, "balanced", seq.corners, res, dot)
    print('\nRoute "balanced" (photosites balanced on the paper, one binomial filter)')
    print(f"{'':34s} {'balanced':>18s} {'mosaic':>16s}")
    print(f"{'read_frame alone (decode+grey)':34s} {read:18.3f} {mosaic_read:16.3f}")
    print(f"{'end to end wall s/frame (prefetch)':34s} {wall:18.3f} {mosaic_wall:16.3f}")
    print(f"{'Tracker.step, all markers (fast)':34s} {steps[STEP]:18.3f}")
    print(f"{'displacement error std, px':34s} {steps['error_px']:18.4f}")


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--compare", type=int, default=3, help="frames for trackpy and NCC")
    ap.add_argument("--rss-frames", type=int, default=500, help="0: skip the memory run")
    ap.add_argument("--rss-run", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    seq = _fullsize_data.full_sequence(args.frames)
    spec = seq.spec
    res, dot = spec.res_px_per_mm, spec.dot_mm
    if args.rss_run:
        print(json.dumps(_fullsize_memory.rss_run(args.rss_run, seq.paths, seq.corners, res, dot)))
        return
    print(f"machine: {_load()} (start)")
    print("\nRAW decode by rawpy/LibRaw alone, s/frame (best of 3)")
    print(
        f"{'file':28s} {'size':>10s} {'MP':>5s} {'unpack':>7s} {'linear':>7s} "
        f"{'grey':>6s} {'bin2x2':>7s} {'mosaic':>7s}"
    )
    rows = {}
    raws = sorted(p for p in RAW_DIR.glob("*") if p.is_file()) if RAW_DIR.is_dir() else []
    for path in [*raws, seq.paths[0]]:
        label = path.name if path in raws else "generated 26 MP DNG (full)"
        rows[label] = r = decode_row(path)
        print(
            f"{label:28s} {r['shape']:>10s} {r['mp']:5.1f} {r['unpack']:7.3f} "
            f"{r['linear']:7.3f} {r['grey']:6.3f} {r['bin']:7.3f} {r['mosaic']:7.3f}"
        )
    full = rows["generated 26 MP DNG (full)"]
    if "imageio_Blackmagic.dng" in rows:
        b = rows["imageio_Blackmagic.dng"]
        scale = full["mp"] / b["mp"]
        print(
            f"{'Blackmagic DNG scaled to 26 MP':28s} {'':>10s} {full['mp']:5.1f} "
            f"{b['unpack'] * scale:7.3f} {b['linear'] * scale:7.3f} {b['grey'] * scale:6.3f} "
            f"{b['bin'] * scale:7.3f} {b['mosaic'] * scale:7.3f}"
        )

    routes = {"linear": (1.0, 0.0), "bayer2x2": (2.0, 0.5)}  # full px = k * px + offset
    results = {}
    for route, (k, off) in routes.items():
        frames = [read_frame(p, route) for p in seq.paths]
        results[route] = engine_steps(
            frames, (seq.corners - off) / k, (seq.truth - off) / k, res / k, dot
        )
        results[route]["frames"] = frames if route == "linear" else None
    print(
        f"\nAnalysis per frame at full size: {spec.shape[1]}x{spec.shape[0]} px, {res:g} px/mm,"
        f" {spec.n_rows}x{spec.n_cols} dots of {dot} mm; s/frame (best of "
        f"{args.frames - 1} tracked frames)"
    )
    print(f"{'step':34s} {'linear (full res)':>18s} {'bayer2x2 (half)':>16s}")
    decode = {"linear": full["linear"], "bayer2x2": full["unpack"]}
    convert = {"linear": full["grey"], "bayer2x2": full["bin"]}
    print(
        f"{'rawpy decode (linear: + demosaic)':34s} {decode['linear']:18.3f} "
        f"{decode['bayer2x2']:16.3f}"
    )
    print(
        f"{'grey conversion / 2x2 binning':34s} {convert['linear']:18.3f} "
        f"{convert['bayer2x2']:16.3f}"
    )
    keys = [k for k in results["linear"] if isinstance(results["linear"][k], float)]
    for key in keys:
        if key in ("error_px",):
            continue
        print(
            f"{key:34s} {results['linear'][key]:18.3f} "
            f"{results['bayer2x2'].get(key, np.nan):16.3f}"
        )
    after = {}
    for route in routes:
        r = results[route]
        after[route] = convert[route] + r[STEP] + r["strain (per frame)"]
    print(
        f"{'analysis after decode (conv+track+strain)':34s} {after['linear']:18.3f} "
        f"{after['bayer2x2']:16.3f}"
    )
    print(
        f"{'analysis/decode ratio':34s} {after['linear'] / decode['linear']:18.2f} "
        f"{after['bayer2x2'] / decode['bayer2x2']:16.2f}"
    )
    lost = {r: convert[r] + results[r][LOST] + results[r]["strain (per frame)"] for r in routes}
    print(
        f"{'  ratio, 1 missing + 1 lost marker':34s} {lost['linear'] / decode['linear']:18.2f} "
        f"{lost['bayer2x2'] / decode['bayer2x2']:16.2f}"
    )
    ratio_lin_engine = (after["linear"] - convert["linear"]) / decode["linear"]
    print(
        f"{'  engine only / decode':34s} {ratio_lin_engine:18.2f} "
        f"{(after['bayer2x2'] - convert['bayer2x2']) / decode['bayer2x2']:16.2f}"
    )
    walls = {
        r: end_to_end(seq.paths, r, (seq.corners - o) / k, res / k, dot)
        for r, (k, o) in routes.items()
    }
    reads = {r: read_alone(seq.paths, r) for r in routes}
    print(
        f"{'read_frame alone (decode+grey)':34s} {reads['linear']:18.3f} {reads['bayer2x2']:16.3f}"
    )
    print(
        f"{'end to end wall s/frame (prefetch)':34s} {walls['linear']:18.3f} "
        f"{walls['bayer2x2']:16.3f}"
    )
    um = {r: 1000 * results[r]["error_px"] / (res / routes[r][0]) for r in routes}
    print(
        f"{'displacement error std, px':34s} {results['linear']['error_px']:18.4f} "
        f"{results['bayer2x2']['error_px']:16.4f}"
    )
    print(f"{'displacement error std, um':34s} {um['linear']:18.3f} {um['bayer2x2']:16.3f}")
    print(
        f"{'frames sent to the full search':34s} {results['linear']['fallbacks']:18d} "
        f"{results['bayer2x2']['fallbacks']:16d}"
    )

    balanced_route(
        seq, *mosaic_route(seq, results["linear"], full, reads["linear"], walls["linear"])
    )

    frames = results["linear"]["frames"][: args.compare]
    rivals = _fullsize_rivals.run(frames, seq.truth, spec.dot_radius_px, spec.pitch_px)
    ours = results["linear"][STEP]
    ours_err = float(results["linear"]["errors"][1 : len(frames)].mean())
    print(f"\nOther locators on the same frames (ROI box, {len(frames)} frames), linear route")
    print(f"{'method':28s} {'s/frame':>8s} {'err px':>8s} {'time ratio':>11s} {'err ratio':>10s}")
    print(f"{'paperstrain (tracking)':28s} {ours:8.3f} {ours_err:8.4f}")
    first = results["linear"]["first frame (once)"]
    print(f"{'paperstrain (first frame)':28s} {first:8.3f}")
    for name, (s, e) in rivals.items():
        print(f"{name:28s} {s:8.3f} {e:8.4f} {s / ours:11.1f} {e / ours_err:10.1f}")
    print("(ratios: method / paperstrain tracking)")
    if args.rss_frames:
        cmd = [
            sys.executable,
            __file__,
            "--frames",
            str(args.frames),
            "--rss-run",
            str(args.rss_frames),
        ]
        out = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        print(
            f"\nMemory: {out['frames']} frames (linear route, DNG decode), peak RSS "
            f"{out['peak_mb']:.0f} MB; RSS after frame n: "
            + ", ".join(f"{k}: {v:.0f}" for k, v in out["rss_mb"].items())
            + f" MB; {out['s_per_frame']:.3f} s/frame wall; {out['lost']} lost"
        )
    print(f"\nmachine: {_load()} (end)")


if __name__ == "__main__":
    main()
