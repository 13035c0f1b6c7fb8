"""Run muDIC on frames from bench_accuracy.py, in muDIC's own venv (/work/venv-mudic).

Usage: ``/work/venv-mudic/bin/python _mudic_run.py FOLDER PITCH_PX``; reads
``FOLDER/in.npz`` (``frames`` (F, M, N), ``points`` (K, 2) row, col in frame 0) and writes
``FOLDER/out.npz`` with ``disp`` (F, K, 2): each point's displacement (row, col),
bilinear in the Q4 element holding it. The mesh spans the points' bounding box grown by
half a pitch, with one element per pitch (each marker sits inside one element).
"""

import sys
from pathlib import Path

import muDIC as dic  # noqa: N813 - the name its documentation uses
import numpy as np
from scipy.interpolate import RegularGridInterpolator


def main():
    folder, pitch = Path(sys.argv[1]), float(sys.argv[2])
    data = np.load(folder / "in.npz")
    frames, points = data["frames"], data["points"]
    stack = dic.image_stack_from_list([f for f in frames])
    lo = points.min(axis=0) - 0.5 * pitch
    hi = points.max(axis=0) + 0.5 * pitch
    n_el = np.maximum(np.round((hi - lo) / pitch).astype(int), 1)
    # muDIC's x is the array's second index (columns), y the first (rows).
    mesh = dic.Mesher().mesh(
        stack,
        Xc1=float(lo[1]),
        Xc2=float(hi[1]),
        Yc1=float(lo[0]),
        Yc2=float(hi[0]),
        n_elx=int(n_el[1]),
        n_ely=int(n_el[0]),
        GUI=False,
    )
    inputs = dic.DICInput(mesh, stack, ref_update_frames=[10**6], maxit=60)
    out = dic.DICAnalysis(inputs).run()
    xn, yn = np.asarray(out.xnodesT), np.asarray(out.ynodesT)  # (nodes, F)
    x0, y0 = xn[:, 0], yn[:, 0]
    xs, ys = np.unique(np.round(x0, 6)), np.unique(np.round(y0, 6))
    disp = np.zeros((frames.shape[0], len(points), 2))
    order = np.lexsort((np.round(x0, 6), np.round(y0, 6)))  # rows of y, then x
    for f in range(frames.shape[0]):
        for axis, field in ((0, yn[:, f] - y0), (1, xn[:, f] - x0)):
            grid = field[order].reshape(len(ys), len(xs))
            interp = RegularGridInterpolator((ys, xs), grid)
            disp[f, :, axis] = interp(points)
    np.savez(folder / "out.npz", disp=disp)


if __name__ == "__main__":
    main()
