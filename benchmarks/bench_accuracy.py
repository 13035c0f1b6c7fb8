"""Accuracy on independently rendered paper: the dot tracker, IC-GN, trackpy and muDIC.

Usage: ``python benchmarks/bench_accuracy.py [--quick] [--no-mudic]`` (run from the
repository root with ``PYTHONPATH=src``).

Each sequence is rendered by ``tests/_paper_render.py`` (written from the physics, no
engine code; seeded), and each method's per-frame displacement errors (against each
printed dot's centre) are scored as Table 1 of the paper: the std over markers, as the
mean over frames, x (col) / y (row) in px. The Cramér-Rao bound (CRB) is that of a
marker's displacement from the pixels within 0.35 pitch of it (both frames noisy).

Methods: (a) the engine's pipeline with the dot template (``analyze``, ROI corners
from the truth, RES and dot size given; ``refine="dots"`` where the engine has it, and
(a') its default, subset correlation); (b) the IC-GN of
``engine/track/_correlation.py`` seeded by the engine's first-frame grid (equal
weights; "+w" with the sensor's noise model); (c) trackpy.locate on the inverted
frames (the nearest feature to each truth, which is generous to it); (d) muDIC (a
finite-element DIC, Q4 mesh over the ROI, displacements interpolated at the markers)
in its own venv ``/work/venv-mudic`` when it exists.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from _paper_render import Deformation, PaperScene, crb_displacement, render, with_noise  # noqa: E402
from napari_paperstrain.engine import (  # noqa: E402
    Parameters,
    Tracks,
    analyze,
    measure,
)
from napari_paperstrain.engine.track._correlation import (  # noqa: E402
    correlate_sequence,
    subset_geometry,
)

MUDIC_PYTHON = Path("/work/venv-mudic/bin/python")
MUDIC_SCRIPT = ROOT / "benchmarks" / "_mudic_run.py"


def _scores(pos: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Mean over frames 1.. of the std over markers of the displacement error, (x, y)."""
    err = (pos - pos[0]) - (truth - truth[0])
    std = np.nanstd(err[1:].reshape(len(pos) - 1, -1, 2), axis=1)
    return float(std[:, 1].mean()), float(std[:, 0].mean())


def _trackpy(frames: list[np.ndarray], truth: np.ndarray, dot_px: float) -> np.ndarray | None:
    """trackpy.locate's features nearest each truth, (F, R, C, 2); None without trackpy."""
    try:
        import trackpy
    except ImportError:
        return None
    trackpy.quiet()
    diameter = int(2 * np.ceil(0.5 * dot_px + 2)) + 1
    out = []
    for frame, tr in zip(frames, truth, strict=True):
        f = trackpy.locate(1.0 - frame, diameter, preprocess=True, engine="numba")
        pts = f[["y", "x"]].to_numpy()
        idx = cKDTree(pts).query(tr.reshape(-1, 2))[1]
        out.append(pts[idx].reshape(tr.shape))
    return np.stack(out)


def _mudic(frames: list[np.ndarray], truth0: np.ndarray, pitch: float) -> np.ndarray | str:
    """muDIC's displacements at the markers (F, R, C, 2), or why there are none."""
    if not MUDIC_PYTHON.exists():
        return "no /work/venv-mudic"
    with tempfile.TemporaryDirectory() as tmp:
        np.savez(Path(tmp) / "in.npz", frames=np.stack(frames), points=truth0.reshape(-1, 2))
        run = subprocess.run(
            [str(MUDIC_PYTHON), str(MUDIC_SCRIPT), tmp, str(pitch)],
            capture_output=True,
            text=True,
            timeout=1800,
        )
        out = Path(tmp) / "out.npz"
        if run.returncode != 0 or not out.exists():
            return "failed: " + (run.stderr.strip().splitlines() or ["?"])[-1][:80]
        disp = np.load(out)["disp"]  # (F, K, 2) displacement (row, col)
    return truth0[None] + disp.reshape(len(frames), *truth0.shape)


def _seed_truth(seq, seed: np.ndarray) -> np.ndarray:
    """Where the material points at ``seed`` (frame 0) are in every frame, (F, R, C, 2)."""
    centre = 0.5 * (np.array(seq.scene.shape, float) - 1)
    out = [(seed - centre) @ A.T + centre + off for A, off in seq.motions]
    return np.stack(out).reshape(seq.truth.shape)


def _strain_errors(pos, valid, analysis, truth, params):
    """(mean-strain error y, x, Poisson error) at the last frame for tracked positions."""
    a = measure(Tracks(analysis.first, params, pos, valid, analysis.strength))
    t = measure(
        Tracks(analysis.first, params, truth, np.ones(valid.shape, bool), analysis.strength)
    )
    return (
        float(a.strain.mean_y[-1] - t.strain.mean_y[-1]),
        float(a.strain.mean_x[-1] - t.strain.mean_x[-1]),
        float(a.poisson[-1] - t.poisson[-1]),
    )


def _crb_text(seq, scene, n_frames) -> str:
    """The CRB column: x/y over the pixels within 0.35 pitch, or empty without noise."""
    if scene.full_well is None:
        return ""
    h = 0.35 * scene.pitch_px
    c = np.stack([crb_displacement(seq, h, f) for f in range(1, n_frames)])
    return f"{np.sqrt(np.mean(c[..., 1] ** 2)):.4f}/{np.sqrt(np.mean(c[..., 0] ** 2)):.4f}"


def _engine_rows(seq, scene, n_frames):
    """(a) the dot template and (a') the engine's default, with the dots' analysis."""
    params = Parameters(res_px_per_mm=scene.res_px_per_mm, dot_mm=scene.dot_mm)
    # (a) is the dot template; where the engine has Parameters.refine, its default
    # (subset correlation) is scored too.
    has_refine = "refine" in {f.name for f in fields(Parameters)}
    if has_refine:
        params = replace(params, refine="dots")
    t0 = time.perf_counter()
    a = analyze(seq.frames, seq.corners, params)
    rows = {
        "(a) dots (engine)": (a.positions, f"{(time.perf_counter() - t0) / n_frames:.2f} s/frame")
    }
    if has_refine:
        t0 = time.perf_counter()
        a_corr = analyze(seq.frames, seq.corners, replace(params, refine="correlation"))
        note = f"{(time.perf_counter() - t0) / n_frames:.2f} s/frame"
        rows["(a') engine default"] = (a_corr.positions, note)
    return rows, a, params


def _correlation_rows(seq, scene, seed, n_frames):
    """(b) the IC-GN from the seeds, equal weights and (noisy) the noise model's."""
    half, step = subset_geometry(scene.pitch_px)
    # The seeds are material points too, a few 0.01 px off the dots' centres: under a
    # strain A their displacement differs from the centres' by (A - I) times that offset,
    # which the Table 1 score counts as error. "@seed" scores the same positions against
    # the seeds' own motion (what a correlation measures; the strains are unaffected).
    seed_truth = _seed_truth(seq, seed)
    variants = [("(b) IC-GN", None)]
    if scene.full_well is not None:
        variants.append(("(b) IC-GN +w", (1 / scene.full_well, scene.read_noise**2)))
    rows = {}
    for name, model in variants:
        t0 = time.perf_counter()
        res = correlate_sequence(seq.frames, seed, subset_half=half, step=step, noise_model=model)
        t_c = time.perf_counter() - t0
        conv = int(res.converged.sum())
        note = f"{t_c / (n_frames - 1):.3f} s/frame, {conv}/{res.converged.size} conv"
        rows[name] = (res.positions.reshape(seq.truth.shape), note)
        rows[name + " @seed"] = (res.positions.reshape(seq.truth.shape), "", seed_truth)
    return rows, seed_truth


def run_case(label, scene, deformation, n_frames, use_mudic, strains=False):
    """Render, run every method, print one row per method."""
    t0 = time.perf_counter()
    seq = render(scene, deformation, n_frames=n_frames)
    t_render = time.perf_counter() - t0
    truth = seq.truth
    rows, a, params = _engine_rows(seq, scene, n_frames)
    if a.positions.shape[1:3] != truth.shape[1:3]:
        print(f"{label}: the engine's grid {a.positions.shape[1:3]} is not the truth's")
        return
    crb = _crb_text(seq, scene, n_frames)
    seed = a.positions[0].reshape(-1, 2)
    more, seed_truth = _correlation_rows(seq, scene, seed, n_frames)
    rows.update(more)
    t0 = time.perf_counter()
    tp = _trackpy(seq.frames, truth, scene.dot_mm * scene.res_px_per_mm)
    rows["(c) trackpy"] = (tp, f"{(time.perf_counter() - t0) / n_frames:.2f} s/frame")
    if use_mudic:
        t0 = time.perf_counter()
        md = _mudic(seq.frames, seed.reshape(truth.shape[1:]), scene.pitch_px)
        note = f"{(time.perf_counter() - t0) / n_frames:.2f} s/frame"
        rows["(d) muDIC"] = (None, md) if isinstance(md, str) else (md, note)
        if not isinstance(md, str):
            rows["(d) muDIC @seed"] = (md, "", seed_truth)
    for name, (pos, note, *own) in rows.items():
        if pos is None:
            print(f"{label:34s} {name:20s} {'-':>15s} {crb:>15s}  {note or 'not installed'}")
            continue
        sx, sy = _scores(pos, own[0] if own else truth)
        extra = ""
        if strains and not own:
            valid = np.isfinite(pos).all(axis=-1)
            ey, ex, enu = _strain_errors(pos, valid, a, truth, params)
            extra = f"  dSy {ey * 1e6:+7.1f} ue, dSx {ex * 1e6:+7.1f} ue, dnu {enu:+.4f}"
        print(f"{label:34s} {name:20s} {sx:7.4f}/{sy:7.4f} {crb:>15s}  {note}{extra}")
    print(f"{'':34s} (rendered in {t_render:.0f} s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="5 frames, no sweep")
    ap.add_argument("--no-mudic", action="store_true")
    ap.add_argument("--sweep-only", action="store_true", help="only the dot size sweep")
    args = ap.parse_args()
    print(
        "# reproduce: PYTHONPATH=src python benchmarks/bench_accuracy.py " + " ".join(sys.argv[1:])
    )
    n = 5 if args.quick else 11
    use_mudic = not args.no_mudic
    if use_mudic and not MUDIC_PYTHON.exists():
        print("# muDIC: no venv at /work/venv-mudic (python3 -m venv, pip install muDIC)")
    base = PaperScene(n_rows=8, n_cols=11, res_px_per_mm=60.0, dot_mm=0.2, supersample=3)
    noisy = with_noise(base)
    print(
        f"# 60 px/mm, 12 px dots, {base.n_rows * base.n_cols} markers, {n} frames; noise: "
        f"{noisy.full_well:.0f} e- at white + {noisy.read_noise} read; blur {base.blur_px} px"
    )
    print(f"{'sequence':34s} {'method':20s} {'std x/y px':>15s} {'CRB x/y':>15s}  notes")
    cases = [
        ("4% stretch + noise + fibres", noisy, Deformation(stretch=0.04, poisson=0.3), True),
        ("2 px shift + noise + fibres", noisy, Deformation(shift=(2.0, 2.0)), False),
        ("3% stretch, no noise", base, Deformation(stretch=0.03, poisson=0.3), False),
        ("shear 0.03, no noise", base, Deformation(shear=0.03), False),
        ("2 px shift, no noise", base, Deformation(shift=(2.0, 2.0)), False),
        ("2 deg rotation, no noise", base, Deformation(rotation_deg=2.0), False),
    ]
    for label, scene, deformation, strains in cases[: 0 if args.sweep_only else None]:
        run_case(label, scene, deformation, n, use_mudic, strains)
    if args.quick:
        return
    # 5 x 6 markers: the engine's strain base (2 m = 4 pitches) needs more than 4 rows.
    print("# sweep: 2 px shift + noise + fibres, 5 x 6 markers, 5 frames")
    for res, dot_mm in [(20, 0.2), (30, 0.25), (60, 0.3), (100, 0.3), (175, 0.23)]:
        scene = replace(noisy, n_rows=5, n_cols=6, res_px_per_mm=res, dot_mm=dot_mm)
        label = f"{res} px/mm, {res * dot_mm:.0f} px dots"
        run_case(label, scene, Deformation(shift=(2.0, 2.0)), 5, use_mudic)


if __name__ == "__main__":
    main()
