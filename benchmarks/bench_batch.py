"""Wall time of ``paperstrain batch`` on generated projects: 1 and N workers, then a rerun.

Usage: ``python benchmarks/bench_batch.py [--projects P] [--frames F] [--workers N]``.

Each project is the demo tensile test (F frames as 16-bit TIFFs) in a folder of its own.
The batch runs once on a local cluster of one worker, once on N workers (fresh results),
and once more with every result current (all skipped: the cost of resuming).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import tifffile

from napari_paperstrain.cli import main as cli
from napari_paperstrain.engine import Parameters, synth
from napari_paperstrain.project import new_project, results_dir, save_project


def _projects(root: Path, n: int, n_frames: int) -> tuple[list[Path], tuple[int, int]]:
    seq = synth.demo_sequence(n_frames=n_frames)
    frames = root / "frames"
    frames.mkdir()
    for i, frame in enumerate(seq.frames):
        tifffile.imwrite(frames / f"IMG_{i + 1}.tif", np.round(frame * 65535).astype(np.uint16))
    paths = []
    for k in range(n):
        folder = root / f"test{k + 1}"
        shutil.copytree(frames, folder / "frames")
        project = new_project(
            folder / "frames", seq.corners, Parameters(), None, folder / "p.json"
        )
        paths.append(save_project(project).path)
    return paths, seq.frames[0].shape


def _batch(paths: list[Path], *options: str) -> float:
    t0 = time.perf_counter()
    code = cli(["batch", *map(str, paths), "--quiet", *options])
    if code != 0:
        raise SystemExit(f"batch failed with status {code}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--projects", type=int, default=6)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        paths, (rows, cols) = _projects(Path(tmp), args.projects, args.frames)
        one = _batch(paths, "--workers", "1")
        for p in paths:
            shutil.rmtree(results_dir(p))
        many = _batch(paths, "--workers", str(args.workers))
        again = _batch(paths, "--workers", str(args.workers))
    n = args.projects
    print(f"\n{n} projects x {args.frames} frames ({cols} x {rows} px), local cluster:")
    print(f"  1 worker    {one:6.1f} s  ({one / n:.2f} s/project)")
    print(f"  {args.workers} workers   {many:6.1f} s  ({many / n:.2f} s/project)")
    print(f"  rerun, all results current: {again:.2f} s (nothing recomputed)")


if __name__ == "__main__":
    main()
