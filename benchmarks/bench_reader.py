"""Lazy open of a long, full-size sequence in napari, and the live preview on it.

Usage (needs a display: the viewer is shown, as a user would see it)::

    xvfb-run -a python benchmarks/bench_reader.py [--frames 100] [--shape 4000 6000]

Writes a folder of uint16 TIFFs (a printed dot grid under sensor noise; 100 frames of
6000 x 4000 px are 4.8 GB) and folders of copies of the real RAW files in
``../shared/data/raw``, into a temporary folder that is deleted at the end. Each folder
is opened by a fresh Python process (so that the peak memory is its own) that shows the
viewer, opens the folder with the plugin's reader and scrolls through a few frames:

* decode: ``read_frame`` of one file, for scale;
* first frame: from ``viewer.open`` to the frame painted on the canvas;
* peak RSS: the process's high-water mark (``VmHWM``), absolute and above the
  napari window alone (measured just before the open);
* step: from ``dims.set_current_step`` to the new frame painted (a decode each);
* again: the first frame of a second open in the same session (no one-time imports).

That the open decodes frame 0 only is shown by ``tests/gui/test_reader.py`` (files
deleted after the open are not missed until their frame is shown).

On the TIFF folder the analysis widget is then docked with an ROI on the dot grid and
the threshold slider is moved: latency from the last move to the preview layers updated
(debounce included), and the longest stall of the GUI thread meanwhile.

``--steps``: instead, how long a forward step of the frame slider freezes the window,
with and without the reader's decode ahead (``_frame_cache``), on generated 26-MP DNGs
and copies of the real DNG and CRW, after a pause on each frame and without pauses.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _bench_gui import PITCH_PX, dot_grid, painted, reset_hwm, vm_hwm_bytes, wait

RAW_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "raw"
SCROLL = (1, 2, 3, 50, -1)  # frames shown after the first (-1: the last)
DWELL_S, N_DWELL, N_QUICK = 2.0, 5, 4  # --steps: pause on a frame; steps with/without it


def write_tiffs(folder: Path, n_frames: int, shape: tuple[int, int]) -> None:
    """Write ``n_frames`` uint16 dot-grid frames (fresh noise each) as uncompressed TIFFs."""
    import tifffile

    base = np.where(dot_grid(shape), 9000, 52000).astype(np.uint16)
    rng = np.random.default_rng(0)
    folder.mkdir()
    for i in range(n_frames):
        noise = rng.integers(0, 3000, size=shape, dtype=np.uint16)
        tifffile.imwrite(folder / f"IMG_{i + 1:04d}.tif", base + noise)


def write_raw_copies(folder: Path, source: Path, n_frames: int) -> None:
    """``n_frames`` copies of one real RAW file (the decode is what matters, not motion)."""
    folder.mkdir()
    for i in range(n_frames):
        shutil.copy(source, folder / f"frame_{i + 1:03d}{source.suffix}")


class _StallMeter:
    """The longest gap between ticks of a 5 ms GUI-thread timer: how long the GUI froze."""

    def __init__(self) -> None:
        from qtpy.QtCore import QTimer

        self.longest, self._last, self._timer = 0.0, time.perf_counter(), QTimer()
        self._timer.setInterval(5)
        self._timer.timeout.connect(self._tick)

    def _tick(self) -> None:
        now = time.perf_counter()
        self.longest = max(self.longest, now - self._last)
        self._last = now

    def start(self) -> None:
        self.longest, self._last = 0.0, time.perf_counter()
        self._timer.start()

    def stop(self) -> float:
        self._timer.stop()
        return self.longest


def measure_open(folder: Path, preview: bool) -> dict:
    """In this process: show a viewer, open ``folder``, scroll; optionally tune a preview."""
    import napari

    from napari_paperstrain.engine.io import list_frames, read_frame

    paths = list_frames(folder)
    t0 = time.perf_counter()
    read_frame(paths[0])
    one_decode = time.perf_counter() - t0
    viewer = napari.Viewer(show=True, title="bench_reader")
    viewer.window.resize(1400, 1000)
    painted(viewer)
    base = vm_hwm_bytes()
    reset_hwm()
    stall = _StallMeter()
    t0 = time.perf_counter()
    (layer,) = viewer.open(folder, plugin="napari-paperstrain")
    opened = time.perf_counter() - t0
    painted(viewer)
    first = time.perf_counter() - t0
    peak_open = vm_hwm_bytes()
    steps = []
    for k in SCROLL:
        t0 = time.perf_counter()
        viewer.dims.set_current_step(0, k % len(paths))
        painted(viewer)
        steps.append(time.perf_counter() - t0)
    peak_scroll = vm_hwm_bytes()
    # The first open of a session also pays one-time imports (dask.array, napari's unit
    # registry): open the folder again, as a user opening a second test would.
    viewer.dims.set_current_step(0, 0)
    t0 = time.perf_counter()
    (again,) = viewer.open(folder, plugin="napari-paperstrain")
    painted(viewer)
    warm = time.perf_counter() - t0
    viewer.layers.remove(again)
    out = {
        "name": folder.name,
        "frames": len(paths),
        "shape": list(layer.data.shape[1:]),
        "one_decode_s": one_decode,
        "open_s": opened,
        "first_frame_s": first,
        "warm_first_frame_s": warm,
        "base_rss": base,
        "peak_open": peak_open,
        "step_mean_s": float(np.mean(steps)),
        "step_max_s": float(np.max(steps)),
        "peak_scroll": peak_scroll,
        "contrast_limits": [float(v) for v in layer.contrast_limits],
    }
    if preview:
        viewer.dims.set_current_step(0, 0)
        out.update(_measure_preview(viewer, layer, stall))
        out["peak_preview"] = vm_hwm_bytes()
    viewer.close()
    return out


def _measure_preview(viewer, layer, stall: _StallMeter) -> dict:
    from qtpy.QtWidgets import QApplication

    from napari_paperstrain.gui import MAXIMA_LAYER, ROI_LAYER, roi_layer_kwargs

    # A 20 x 16-dot ROI in the middle of the frame; dot centres are at (k + 1/2) pitch.
    m, n = layer.data.shape[1:]
    r0, c0 = (m // PITCH_PX) // 2 - 10, (n // PITCH_PX) // 2 - 8
    rows = (np.array([r0, r0, r0 + 19, r0 + 19]) + 0.5) * PITCH_PX - 0.5
    cols = (np.array([c0, c0 + 15, c0 + 15, c0]) + 0.5) * PITCH_PX - 0.5
    viewer.add_points(np.column_stack([rows, cols]), name=ROI_LAYER, **roi_layer_kwargs())
    t0 = time.perf_counter()
    _, widget = viewer.window.add_plugin_dock_widget("napari-paperstrain", "Paper strain analysis")
    docked = time.perf_counter() - t0
    tune = widget.tune
    stall.start()  # the estimate and the first preview run in the worker from here
    wait(lambda: widget.state.first is not None and not tune.busy)
    estimate = time.perf_counter() - t0 - docked
    estimate_stall = stall.stop()
    maxima = viewer.layers[MAXIMA_LAYER]
    updated: list[float] = []

    def on_data(event) -> None:
        updated.append(time.perf_counter())

    maxima.events.data.connect(on_data)
    latencies, computes, stalls = [], [], []
    for target in (0.5, 1.2, 0.8):
        auto = tune.threshold.value()
        updated.clear()
        stall.start()
        for i in range(1, 6):  # a quick drag: five positions, 20 ms apart
            tune.slider.setValue(round(tune.slider.value() * (1 + (target - 1) * i / 5)))
            time.sleep(0.02)
            QApplication.processEvents()
        t_last = time.perf_counter()
        wait(lambda: not tune.busy)
        stalls.append(stall.stop())
        latencies.append(updated[-1] - t_last)
        computes.append(tune.last_preview_seconds)
        tune.threshold.setValue(auto)
        wait(lambda: not tune.busy)
    maxima.events.data.disconnect(on_data)
    return {
        "dock_s": docked,
        "estimate_s": estimate,
        "estimate_stall_s": estimate_stall,
        "preview_latency_s": float(np.median(latencies)),
        "preview_compute_s": float(np.median(computes)),
        "preview_stall_s": float(np.max(stalls)),
        "preview_maxima": tune.n_maxima,
    }


def write_dngs(folder: Path, n_frames: int, shape: tuple[int, int]) -> None:
    """``n_frames`` Bayer DNGs of the dot grid under fresh noise (full size: a camera's)."""
    from napari_paperstrain.engine.synth import write_dng

    base = np.where(dot_grid(shape), 0.15, 0.8)
    rng = np.random.default_rng(0)
    folder.mkdir()
    for i in range(n_frames):
        write_dng(folder / f"IMG_{i + 1:03d}.dng", base + rng.normal(0, 0.02, shape))


def measure_steps(folder: Path, prefetch: bool) -> dict:
    """In this process: step forward after a pause on each frame, then without pauses.

    napari decodes the frame on its GUI thread, so the time from ``set_current_step`` to
    the frame painted is the time the window is frozen.
    """
    import napari

    from napari_paperstrain.gui import read_sequence

    viewer = napari.Viewer(show=True, title="bench_reader steps")
    ((data, kwargs, _),) = read_sequence(folder, prefetch=prefetch)
    viewer.add_image(data, **kwargs)
    viewer.dims.set_current_step(0, 0)
    painted(viewer)
    out: dict = {"name": folder.name, "prefetch": prefetch, "shape": list(data.shape[1:])}
    quick = range(1 + N_DWELL, 1 + N_DWELL + N_QUICK)
    for key, dwell, steps in (("dwell", DWELL_S, range(1, 1 + N_DWELL)), ("quick", 0.0, quick)):
        times = []
        for i in steps:
            end = time.perf_counter() + dwell  # the user looks at the frame meanwhile
            wait(lambda end=end: time.perf_counter() >= end)
            t0 = time.perf_counter()
            viewer.dims.set_current_step(0, i)
            painted(viewer)
            times.append(time.perf_counter() - t0)
        out[key] = [float(np.median(times)), float(np.max(times))]
    # The whole process's peak (napari included): a decode's own buffers come and go, so
    # a peak above a reset baseline would depend on what the allocator kept from before.
    out["peak_gb"] = vm_hwm_bytes() / 1e9
    viewer.close()
    return out


def report_steps(rows: list[dict]) -> None:
    """The stepping table: GUI freeze per forward step, with and without the prefetch."""
    head = f"{'folder':<22}{'frame px':>11}{'prefetch':>9}{'paused: median s':>17}{'max s':>7}"
    print(head + f"{'no pause: median s':>19}{'max s':>7}{'peak GB':>9}\n" + "-" * 99)
    for r in rows:
        m, n = r["shape"]
        print(
            f"{r['name']:<22}{f'{n}x{m}':>11}{'on' if r['prefetch'] else 'off':>9}"
            f"{r['dwell'][0]:>17.3f}{r['dwell'][1]:>7.3f}{r['quick'][0]:>19.3f}"
            f"{r['quick'][1]:>7.3f}{r['peak_gb']:>9.2f}"
        )
    print(
        f"step: set_current_step to the frame painted (GUI thread blocked); paused: {N_DWELL} "
        f"steps, each after {DWELL_S:.0f} s on the frame; no pause: {N_QUICK} steps back to "
        f"back; peak: the process's RSS high-water mark; load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )


def _child(folder: Path, flag: str) -> dict | None:
    run = subprocess.run(
        [sys.executable, __file__, "--child", str(folder), *([flag] if flag else [])],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    if run.returncode:
        print(f"{folder.name}: failed\n{run.stderr[-2000:]}", file=sys.stderr)
        return None
    return json.loads(run.stdout.strip().splitlines()[-1])


def main_steps(shape: tuple[int, int]) -> None:
    """Write the step folders, measure each with the prefetch off and on, print the table."""
    tmp, n = Path(tempfile.mkdtemp(prefix="bench_reader_steps_")), 1 + N_DWELL + N_QUICK
    try:
        folders = [tmp / f"dng_{n}x{shape[1]}x{shape[0]}"]
        write_dngs(folders[0], n, shape)
        for raw in sorted(RAW_DIR.glob("*.*")) if RAW_DIR.is_dir() else []:
            if raw.is_file() and raw.suffix.lower() in (".dng", ".crw"):
                folders.append(tmp / f"raw_{raw.suffix[1:].lower()}_{n}")
                write_raw_copies(folders[-1], raw, n)
        rows = [_child(f, flag) for f in folders for flag in ("--no-prefetch", "--prefetch")]
        report_steps([r for r in rows if r is not None])
    finally:
        shutil.rmtree(tmp)


def _gb(n: int) -> str:
    return f"{n / 1e9:.2f}"


def report(rows: list[dict]) -> None:
    """Print the table of the open and scroll figures, then the preview figures."""
    head = (
        f"{'folder':<24}{'frames':>7}{'frame px':>11}{'decode s':>9}{'1st frame s':>12}"
        f"{'again s':>8}{'step s':>8}{'base GB':>8}{'peak GB':>8}{'+open GB':>9}{'+scroll GB':>11}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        m, n = r["shape"]
        print(
            f"{r['name']:<24}{r['frames']:>7}{f'{n}x{m}':>11}{r['one_decode_s']:>9.2f}"
            f"{r['first_frame_s']:>12.2f}{r['warm_first_frame_s']:>8.2f}{r['step_mean_s']:>8.2f}"
            f"{_gb(r['base_rss']):>8}{_gb(r['peak_scroll']):>8}"
            f"{_gb(r['peak_open'] - r['base_rss']):>9}{_gb(r['peak_scroll'] - r['base_rss']):>11}"
        )
    print(
        "decode: read_frame of one file; 1st frame: viewer.open to the frame painted, first "
        "open of the session; again: the same, second open; step: mean time to show frames "
        f"{SCROLL}; base: RSS of the empty viewer; peak: high-water mark (open + scroll); "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    for r in rows:
        if "preview_latency_s" in r:
            print(
                f"\npreview on {r['name']} (ROI 20 x 16 dots): widget docked in "
                f"{r['dock_s']:.2f} s; first estimate + preview {r['estimate_s']:.2f} s "
                f"(longest GUI stall {1e3 * r['estimate_stall_s']:.0f} ms); "
                f"threshold drag -> layers updated {1e3 * r['preview_latency_s']:.0f} ms "
                f"(worker {1e3 * r['preview_compute_s']:.0f} ms, longest GUI stall "
                f"{1e3 * r['preview_stall_s']:.0f} ms); peak RSS {_gb(r['peak_preview'])} GB"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--shape", type=int, nargs=2, default=(4000, 6000), metavar=("M", "N"))
    ap.add_argument("--raw-copies", type=int, default=30)
    ap.add_argument("--no-preview", action="store_true", help="skip the preview figures")
    ap.add_argument("--steps", action="store_true", help="only the forward-step stalls")
    ap.add_argument("--step-shape", type=int, nargs=2, default=(4160, 6240), metavar=("M", "N"))
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    for hidden in ("--preview", "--prefetch", "--no-prefetch"):
        ap.add_argument(hidden, action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None and (args.prefetch or args.no_prefetch):
        print(json.dumps(measure_steps(args.child, args.prefetch)))
        return
    if args.child is not None:  # one measurement, in a fresh process
        print(json.dumps(measure_open(args.child, args.preview)))
        return
    if args.steps:
        main_steps(tuple(args.step_shape))
        return
    need = args.frames * args.shape[0] * args.shape[1] * 2
    tmp = Path(tempfile.mkdtemp(prefix="bench_reader_"))
    free = shutil.disk_usage(tmp).free
    if free < 1.2 * need:
        raise SystemExit(f"{tmp}: {_gb(free)} GB free, the TIFFs need {_gb(need)} GB")
    try:
        t0 = time.perf_counter()
        tiffs = tmp / f"tiff_{args.frames}x{args.shape[1]}x{args.shape[0]}"
        write_tiffs(tiffs, args.frames, tuple(args.shape))
        print(f"wrote {args.frames} TIFFs ({_gb(need)} GB) in {time.perf_counter() - t0:.0f} s")
        jobs = [(tiffs, not args.no_preview)]
        for raw in sorted(RAW_DIR.glob("*.*")) if RAW_DIR.is_dir() else []:
            folder = tmp / f"raw_{raw.suffix[1:].lower()}_{args.raw_copies}"
            write_raw_copies(folder, raw, args.raw_copies)
            jobs.append((folder, False))
        rows = []
        for folder, preview in jobs:
            row = _child(folder, "--preview" if preview else "")
            if row is not None:
                rows.append(row)
        report(rows)
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
