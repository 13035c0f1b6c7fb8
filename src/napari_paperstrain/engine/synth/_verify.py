"""Verification as in section 2.4: sequences with known affine motion, and Table 1.

For each motion of Table 1 a sequence is rendered (:mod:`.synth`), tracked by the full
pipeline, and every marker's displacement from frame 0 is compared with the true one.
As in the paper, the figure of merit is the standard deviation over the markers of the
displacement error in each frame, averaged over the frames (and its maximum).

For noisy sequences the reference is the Cramér-Rao bound of one marker's displacement
between two frames under additive white Gaussian noise of standard deviation ``sigma``:
``var >= sigma^2 / sum_p (dI/dy)^2`` for each frame's position, the sum running over
the dot's own cell, so the displacement's bound is the sum of the two frames' bounds.
The derivative image comes from rendering the noise-free frame shifted by +-delta.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from napari_paperstrain.engine._analysis import Analysis
from napari_paperstrain.engine._params import REFINES, Parameters
from napari_paperstrain.engine._pipeline import analyze
from napari_paperstrain.engine.synth._paper import (
    Motion,
    PaperSpec,
    grid_centres,
    image_centre,
    make_sequence,
    motion_series,
    render_frame,
)

__all__ = [
    "CASES",
    "PAPER_TABLE1",
    "VerificationRow",
    "cramer_rao_displacement",
    "format_estimators",
    "format_table",
    "run_case",
    "table1",
    "table1_estimators",
]

#: The five sequences of section 2.4: (label, kind, amount at the last frame).
CASES = (
    ("Vertical translation", "translation", 2.0),
    ("Translation at an angle", "translation_angle", 15.0),
    ("Rotation", "rotation", 2.0),
    ("Scaling in one direction", "scaling", 0.03),
    ("Shear", "shear", 0.03),
)

#: Table 1 of Pełczyński, Szewczyk & Bieńkowska, "Single-camera system for measuring
#: paper deformations based on image analysis", section 2.4 ("Standard deviation of the
#: marker movement determined from the motion model used in synthesised test sequences"):
#: by motion, (mean x, mean y, max x, max y) in px, x horizontal and y vertical; "mean"
#: is the average over the sequence's frames of the std over the markers, "max" its largest.
PAPER_TABLE1 = {
    "translation": (0.0019, 0.0021, 0.0044, 0.0037),
    "translation_angle": (0.0026, 0.0024, 0.0040, 0.0049),
    "rotation": (0.0030, 0.0025, 0.0056, 0.0039),
    "scaling": (0.0187, 0.0367, 0.0361, 0.0707),
    "shear": (0.0244, 0.0236, 0.0483, 0.0453),
}

VERIFY_SPEC = PaperSpec(
    shape=(380, 500),
    res_px_per_mm=23.3,
    dot_mm=0.25,
    n_rows=12,
    n_cols=16,
    texture=0.015,
    n_fibres=0,
    falloff=0.1,
    blur_px=0.9,
    seed=3,
)


@dataclass(frozen=True)
class VerificationRow:
    """Displacement errors of one sequence, in px.

    Attributes
    ----------
    label : str
        The sequence's name in the table.
    kind : str
        The motion (:func:`motion_series`).
    mean_std_x, mean_std_y : float
        Mean over the frames of the standard deviation over the markers of the
        displacement error along x and y, px.
    max_std_x, max_std_y : float
        The largest of those standard deviations over the frames, px.
    markers : int
        Markers found in frame 0.
    lost : int
        Marker-frames not tracked.
    crb_ratio : float
        RMS displacement error over the Cramér-Rao bound (NaN without sensor noise).
    """

    label: str
    kind: str
    mean_std_x: float
    mean_std_y: float
    max_std_x: float
    max_std_y: float
    markers: int
    lost: int
    crb_ratio: float = float("nan")


def _tensor_errors(analysis: Analysis, truth: np.ndarray) -> np.ndarray:
    disp = analysis.positions - analysis.positions[0]
    true_disp = truth - truth[0]
    return (disp - true_disp)[1:]


def cramer_rao_displacement(spec: PaperSpec, motion: Motion, sigma: float) -> np.ndarray:
    """Cramér-Rao bound (variance, px^2) of each dot's (y, x) position in one frame.

    Parameters
    ----------
    spec : PaperSpec
        The paper; its noise is ``sigma``, not ``spec.noise_sigma``.
    motion : Motion
        The frame's motion.
    sigma : float
        Sensor noise (sigma), grey levels.

    Returns
    -------
    ndarray of shape (R, C, 2)
    """
    delta = 1e-3
    clean = replace(spec, noise_sigma=0.0)
    centres = motion.apply(grid_centres(spec).reshape(-1, 2), image_centre(spec))
    info = []
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = delta
        plus = render_frame(clean, Motion(motion.matrix, np.asarray(motion.offset) + step))
        minus = render_frame(clean, Motion(motion.matrix, np.asarray(motion.offset) - step))
        deriv = (plus.astype(float) - minus.astype(float)) / (2 * delta)
        yy, xx = np.mgrid[0 : spec.shape[0], 0 : spec.shape[1]]
        per_dot = []
        half = 0.5 * spec.pitch_px
        for cy, cx in centres:
            cell = (np.abs(yy - cy) < half) & (np.abs(xx - cx) < half)
            per_dot.append(np.sum(deriv[cell] ** 2))
        info.append(np.array(per_dot))
    var = sigma**2 / np.stack(info, axis=-1)
    return var.reshape(spec.n_rows, spec.n_cols, 2)


def run_case(
    label: str,
    kind: str,
    amount: float,
    spec: PaperSpec = VERIFY_SPEC,
    n_frames: int = 6,
    give_res: bool = True,
    *,
    refine: str = "correlation",
) -> VerificationRow:
    """Render, track and score one sequence; the CRB ratio when ``spec`` has noise.

    Parameters
    ----------
    label : str
        The row's name.
    kind : str
        The motion (:func:`motion_series`).
    amount : float
        The last frame's motion, in the kind's unit.
    spec : PaperSpec, optional
        The paper (the verification's by default).
    n_frames : int, optional
        Frames of the sequence.
    give_res : bool, optional
        Give the analysis the true RES and dot size (else it estimates them).
    refine : {"correlation", "dots", "paraboloid"}, optional
        How tracked markers are measured (:attr:`Parameters.refine`).

    Returns
    -------
    VerificationRow
        The sequence's errors.
    """
    motions = motion_series(kind, n_frames, amount)
    seq = make_sequence(spec, motions)
    params = Parameters(
        res_px_per_mm=spec.res_px_per_mm if give_res else None,
        dot_mm=spec.dot_mm if give_res else None,
        refine=refine,
    )
    analysis = analyze(seq.frames, seq.corners, params)
    err = _tensor_errors(analysis, seq.true_positions)
    std = np.nanstd(err, axis=(1, 2))
    ratio = float("nan")
    if spec.noise_sigma > 0:
        crb0 = cramer_rao_displacement(spec, motions[0], spec.noise_sigma)
        crbs = [crb0 + cramer_rao_displacement(spec, mo, spec.noise_sigma) for mo in motions[1:]]
        bound = np.sqrt(np.mean(np.stack(crbs)))
        ratio = float(np.sqrt(np.nanmean(err**2)) / bound)
    lost = int((~analysis.valid).sum())
    return VerificationRow(
        label,
        kind,
        float(std[:, 1].mean()),
        float(std[:, 0].mean()),
        float(std[:, 1].max()),
        float(std[:, 0].max()),
        int(analysis.valid[0].sum()),
        lost,
        ratio,
    )


def run_image_case(
    image: np.ndarray,
    corners: np.ndarray,
    label: str,
    kind: str,
    amount: float,
    params: Parameters = Parameters(),
    n_frames: int = 6,
) -> VerificationRow:
    """Score one Table 1 motion applied to a given photograph (:mod:`._warp`).

    The truth is the motion applied to the markers found in frame 0, as in section 2.4.
    """
    from napari_paperstrain.engine.synth._warp import expected_positions, warp_sequence

    centre = (np.array(image.shape, dtype=float) - 1) / 2
    motions = motion_series(kind, n_frames, amount)
    frames = warp_sequence(image, motions, centre)
    analysis = analyze(frames, corners, params)
    truth = expected_positions(analysis.positions[0], motions, centre)
    err = _tensor_errors(analysis, truth)
    std = np.nanstd(err, axis=(1, 2))
    return VerificationRow(
        label,
        kind,
        float(std[:, 1].mean()),
        float(std[:, 0].mean()),
        float(std[:, 1].max()),
        float(std[:, 0].max()),
        int(analysis.valid[0].sum()),
        int((~analysis.valid).sum()),
    )


def table1_from_image(
    image: np.ndarray, corners: np.ndarray, params: Parameters = Parameters(), n_frames: int = 6
) -> list[VerificationRow]:
    """The five Table 1 motions applied to a given photograph of printed paper.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        A grey photograph of a printed dot grid, moved by each case's known motion.
    corners : ndarray of shape (4, 2)
        Its four ROI corner dots (row, col) px.
    params : Parameters, optional
        The analysis parameters of every case.
    n_frames : int, optional
        Frames per sequence.

    Returns
    -------
    list of VerificationRow
        One row per case of Table 1.
    """
    return [
        run_image_case(image, corners, label, kind, amount, params, n_frames)
        for label, kind, amount in CASES
    ]


def table1(
    n_frames: int = 6,
    noise_levels: tuple[float, ...] = (0.01, 0.03),
    *,
    refine: str = "correlation",
) -> list[VerificationRow]:
    """All five Table 1 cases noise-free, then the noisy cases with their CRB ratio.

    Parameters
    ----------
    n_frames : int, optional
        Frames per sequence.
    noise_levels : tuple of float, optional
        Sensor noise (sigma) of each noisy case, grey levels.
    refine : {"correlation", "dots", "paraboloid"}, optional
        How tracked markers are measured (:attr:`Parameters.refine`).

    Returns
    -------
    list of VerificationRow
        One per case, in the order of the paper's table.
    """
    rows = [
        run_case(label, kind, amount, n_frames=n_frames, refine=refine)
        for label, kind, amount in CASES
    ]
    for sigma in noise_levels:
        # Noise cases on a paper without texture: the bound is the dot's own.
        noisy = replace(VERIFY_SPEC, texture=0.0, falloff=0.0, noise_sigma=sigma)
        rows.append(
            run_case(
                f"Translation 2 px, noise {sigma:g}",
                "translation",
                2.0,
                noisy,
                n_frames,
                refine=refine,
            )
        )
    return rows


def table1_estimators(
    n_frames: int = 6,
    refines: tuple[str, ...] = REFINES,
    *,
    image: np.ndarray | None = None,
    corners: np.ndarray | None = None,
    params: Parameters = Parameters(),
) -> dict[str, list[VerificationRow]]:
    """The five noise-free Table 1 cases once per estimator (:attr:`Parameters.refine`).

    Parameters
    ----------
    n_frames : int, optional
        Frames per sequence.
    refines : tuple of str, optional
        The estimators, each one of :data:`REFINES`.
    image : ndarray of shape (M, N), optional
        A photograph to move instead of the generated paper (:func:`table1_from_image`).
    corners : ndarray of shape (4, 2), optional
        Its four ROI corner dots (row, col) px; needed with ``image``.
    params : Parameters, optional
        The analysis parameters with ``image`` (its ``refine`` is each estimator's).

    Returns
    -------
    dict of str to list of VerificationRow
        By estimator, one row per case of Table 1 in :data:`CASES` order.
    """
    if image is None:
        return {r: table1(n_frames, noise_levels=(), refine=r) for r in refines}
    return {
        r: table1_from_image(image, corners, replace(params, refine=r), n_frames) for r in refines
    }


def format_estimators(by_refine: dict[str, list[VerificationRow]]) -> str:
    """The estimators' Table 1 errors side by side, then the paper's, in px.

    Parameters
    ----------
    by_refine : dict of str to list of VerificationRow
        The rows of :func:`table1_estimators`, by estimator: the same noise-free
        motions of Table 1 in the same order for each.

    Returns
    -------
    str
        One line per case: each estimator's ``mean x/y`` and ``max x/y`` (mean over the
        frames and largest of the std over the markers of the displacement error) and
        its marker-frames lost, then the paper's Table 1 figures, under two header lines
        naming the estimators and the columns.
    """
    names = [*by_refine, "paper (Table 1)"]
    width = 2 * 14 + 5
    top = f"{'':26s}" + "".join(f" {n:^{width}s}" for n in names[:-1]) + f" {names[-1]:^28s}"
    cols = f" {'mean x/y':>13s} {'max x/y':>13s}"
    head = f"{'sequence':26s}" + (cols + f" {'lost':>5s}") * len(by_refine) + cols
    lines = [top.rstrip(), head, "-" * len(head)]
    for same in zip(*by_refine.values(), strict=True):
        line = f"{same[0].label:26s}"
        for r in same:
            line += (
                f" {r.mean_std_x:.4f}/{r.mean_std_y:.4f} {r.max_std_x:.4f}/{r.max_std_y:.4f}"
                f" {r.lost:5d}"
            )
        p = PAPER_TABLE1[same[0].kind]
        line += f" {p[0]:.4f}/{p[1]:.4f} {p[2]:.4f}/{p[3]:.4f}"
        lines.append(line)
    return "\n".join(lines)


def format_table(rows: list[VerificationRow]) -> str:
    """Table 1 layout: our figures beside the paper's, in px.

    Parameters
    ----------
    rows : list of VerificationRow
        The rows of :func:`table1`.

    Returns
    -------
    str
        The table, one line per row under a header.
    """
    head = (
        f"{'sequence':34s} {'mean sx':>8s} {'mean sy':>8s} {'max sx':>8s} {'max sy':>8s}"
        f" {'paper mean x/y':>15s} {'CRB':>6s} {'lost':>5s}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        paper = PAPER_TABLE1.get(r.kind) if "noise" not in r.label else None
        ref = f"{paper[0]:.4f}/{paper[1]:.4f}" if paper else ""
        crb = f"{r.crb_ratio:.2f}" if np.isfinite(r.crb_ratio) else ""
        lines.append(
            f"{r.label:34s} {r.mean_std_x:8.4f} {r.mean_std_y:8.4f} {r.max_std_x:8.4f} "
            f"{r.max_std_y:8.4f} {ref:>15s} {crb:>6s} {r.lost:5d}"
        )
    return "\n".join(lines)
