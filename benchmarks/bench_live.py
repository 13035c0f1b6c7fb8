"""``paperstrain watch``: latency from a frame's file being complete to its line in live.csv.

Usage::

    python benchmarks/bench_live.py [--demo-frames 10] [--full-frames 4] [--interval 1.0]

A thread plays the camera: it writes each frame under a temporary name and renames it
into the watched folder (the moment the file is complete), one every ``--interval``
seconds; another thread tails ``live.csv`` and notes when each frame's line appears.
``watch`` runs in this process, as from the command line. Printed per sequence: the
latency of frame 0 (its set-up: RES, dots, grid, the tracker's references) and of the
later frames (median and worst), what the watch itself spends before reading a file
(its completeness check: size and time unchanged for 0.15 s), and for the full-size
frames rawpy's decode of one (unpack + LibRaw's demosaic, best of 2), for the targets:

* demo frames (420 x 360 px): at most 0.5 s;
* 26 MP RAW frames (benchmarks/_fullsize_data.py's DNGs): at most 1.5 x rawpy's decode.

Then the machine log: how long ``LiveLog`` takes to read a growing export again (a
10-minute test logged at 50 Hz).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rawpy

# The full-size DNGs (benchmarks/) and the TIFF writer of the tests (tests/_frames.py).
sys.path[:0] = [str(Path(__file__).parent), str(Path(__file__).resolve().parents[1] / "tests")]

from napari_paperstrain.cli import main  # noqa: E402
from napari_paperstrain.engine import synth  # noqa: E402
from napari_paperstrain.engine.io._decode import _LINEAR_RAW  # noqa: E402
from napari_paperstrain.workflow import LiveLog  # noqa: E402


def _tail(path: Path, seen: dict[str, float], stop: threading.Event) -> None:
    """Note when each line of ``path`` appears (by its file name)."""
    done = 0
    while not stop.is_set():
        if path.exists():
            lines = path.read_text().splitlines()[1:]
            now = time.perf_counter()
            for line in lines[done:]:
                if line.endswith(("\n", "")) and line.count(",") >= 10:
                    seen.setdefault(line.split(",")[1], now)
            done = len(seen)
        time.sleep(0.002)


def run_watch(files: list[Path], roi: np.ndarray, interval: float, extra: list[str]) -> dict:
    """Latency (s) of each frame, from its rename into the folder to its line."""
    work = Path(tempfile.mkdtemp(prefix="bench-live-"))
    try:
        folder, out = work / "camera", work / "out"
        folder.mkdir()
        complete: dict[str, float] = {}
        seen: dict[str, float] = {}

        def camera() -> None:
            for k, path in enumerate(files):
                tmp = folder / (path.name + ".part")
                shutil.copyfile(path, tmp)
                os.rename(tmp, folder / path.name)
                complete[path.name] = time.perf_counter()
                time.sleep(interval)
                while k == 0 and path.name not in seen:  # the test starts once set up
                    time.sleep(0.01)

        stop = threading.Event()
        tail = threading.Thread(target=_tail, args=(out / "live.csv", seen, stop), daemon=True)
        tail.start()
        cam = threading.Thread(target=camera, daemon=True)
        cam.start()
        roi_text = ",".join(f"{v:.2f}" for v in roi.ravel())
        args = ["watch", str(folder), "--roi", roi_text, "--out", str(out), "--quiet"]
        code = main([*args, "--idle-timeout", str(max(2.0, 2 * interval)), *extra])
        cam.join()
        time.sleep(0.05)
        stop.set()
        tail.join()
        assert code == 0, code
        return {n: seen[n] - complete[n] for n in complete if n in seen}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def report(label: str, latency: dict, names: list[str], target: float) -> None:
    first = latency.get(names[0], np.nan)
    later = np.array([latency[n] for n in names[1:] if n in latency])
    print(f"\n{label}: {len(latency)} of {len(names)} lines")
    print(f"  frame 0 (set-up)       {first:7.3f} s")
    print(f"  later frames, median   {np.median(later):7.3f} s   worst {later.max():7.3f} s")
    ok = "met" if later.max() <= target else "NOT met"
    print(f"  target                 {target:7.3f} s   ({ok} by the worst)")


def rawpy_decode(path: Path) -> float:
    best = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        with rawpy.imread(os.fspath(path)) as raw:
            raw.postprocess(**_LINEAR_RAW)
        best = min(best, time.perf_counter() - t0)
    return best


def bench_log() -> None:
    t = np.arange(0, 601, 0.02)
    rows = [f"{a:.2f},{10 * a:.4f},{a / 100:.5f}\n" for a in t]
    n = 30000  # 10 min at 50 Hz, then 1 s more
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "machine.csv"
        path.write_text("Time [s],Force [N],Crosshead [mm]\n" + "".join(rows[:n]))
        log = LiveLog(path, min_interval_s=0.0)
        t0 = time.perf_counter()
        log.force(599.0, 0.0)
        whole = time.perf_counter() - t0
        with open(path, "a") as fh:
            fh.write("".join(rows[n:]))
        t0 = time.perf_counter()
        force = log.force(600.5, 0.0)
        step = time.perf_counter() - t0
    assert len(log.log) == len(rows) and abs(force - 6005.0) < 1e-6, (len(log.log), force)
    print(
        f"\nmachine log of {n} rows (10 min at 50 Hz): first read {whole:.3f} s; "
        f"1 s more ({len(rows) - n} rows) read on in {step * 1e3:.1f} ms"
    )


def main_bench() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demo-frames", type=int, default=10)
    p.add_argument("--full-frames", type=int, default=4, help="0: no full-size frames")
    p.add_argument("--interval", type=float, default=1.0, help="s between demo frames")
    args = p.parse_args()
    print(f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    seq = synth.demo_sequence(n_frames=args.demo_frames)
    with tempfile.TemporaryDirectory() as tmp:
        from _frames import write_tiffs

        folder = write_tiffs(seq.frames, Path(tmp))
        files = sorted(folder.iterdir(), key=lambda q: int(q.stem[4:]))
        lat = run_watch(files, seq.corners, args.interval, [])
        report("demo frames, 420 x 360 px TIFF", lat, [f.name for f in files], 0.5)
    if args.full_frames:
        from _fullsize_data import full_sequence

        full = full_sequence(args.full_frames)
        decode = rawpy_decode(full.paths[0])
        print(f"\nrawpy decode of one 26 MP DNG (unpack + demosaic, best of 2): {decode:.3f} s")
        # A frame every 2 s (the slowest camera) or slower, so that no lag adds up.
        interval = max(2.0, 2.5 * decode)
        res = ["--res", str(full.spec.res_px_per_mm), "--dot-mm", str(full.spec.dot_mm)]
        lat = run_watch(full.paths, full.corners, interval, res)
        names = [q.name for q in full.paths]
        report("26 MP DNG frames", lat, names, 1.5 * decode)
    bench_log()


if __name__ == "__main__":
    main_bench()
