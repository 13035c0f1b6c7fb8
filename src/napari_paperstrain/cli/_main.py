"""The ``paperstrain`` command line: analyze, verify, demo.

The flags, file names and CSV columns of ``analyze`` are a contract other tools rely
on; see :mod:`napari_paperstrain.engine.io._results` for the files.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np
from tqdm import tqdm

from napari_paperstrain.cli._geometry import (
    add_geometry_arguments,
    calibrated_lens,
    choose_corners,
    report_geometry,
)
from napari_paperstrain.cli._programme import add_programme_commands
from napari_paperstrain.cli._project import add_project_commands
from napari_paperstrain.cli._rig_flags import (
    add_machine_arguments,
    add_output_arguments,
    local_nodes,
    output_options,
    rig_options,
)
from napari_paperstrain.engine import (
    REFINES,
    Analysis,
    CornerError,
    FrameError,
    Parameters,
    measure,
)
from napari_paperstrain.engine.io import (
    STDERR_LOCK,
    FrameSequence,
    MachineLog,
    analysis_warnings,
    atomic_write,
    break_frame,
    numbering_gaps,
    open_sequence,
    read_frame_list,
)
from napari_paperstrain.engine.strain import (
    NodeChoice,
    fit_poisson,
    grid_load_angle,
    load_axes_strains,
    local_curves,
    poisson_ratio,
)
from napari_paperstrain.project import save_project
from napari_paperstrain.workflow import (
    OutputOptions,
    RigOptions,
    RunResult,
    check_rig_inputs,
    check_target,
    drain,
    iter_run,
    replace_dir,
    tracks_from_results,
    write_run,
)

__all__ = ["main"]


def _finite_number(text: str) -> float:
    """An argparse ``type``: a threshold, a finite number (``nan``, ``inf``, 1e308 are not)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    # Far beyond any filtered image's values; above float32's range skimage's comparison
    # overflows, with a two-line RuntimeWarning.
    if not (np.isfinite(value) and abs(value) <= 1e6):
        raise argparse.ArgumentTypeError(f"{text!r}: give a finite number (|T| up to 1e6)")
    return value


class UsageError(ValueError):
    """Bad input: reported as one line on stderr with exit status 2.

    A ValueError, as every other bad input: ``python -m napari_paperstrain.cli._main``
    runs this module twice (as ``__main__`` and imported), and another command raising the
    imported module's class is still caught by ``main``.
    """


def parse_roi(text: str) -> np.ndarray:
    """``Y0,X0,Y1,X1,Y2,X2,Y3,X3`` to a (4, 2) array of (row, col)."""
    try:
        values = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise UsageError(
            f"--roi {text!r}: not numbers; give 8 comma-separated pixel values "
            "Y0,X0,Y1,X1,Y2,X2,Y3,X3 (row, col of the four corner dots)"
        ) from None
    if len(values) != 8:
        raise UsageError(
            f"--roi needs 8 values (row, col of 4 corner dots), got {len(values)}; "
            "example: --roi 40,52,40,310,402,310,402,52"
        )
    return np.array(values).reshape(4, 2)


def run_with_progress(
    frames,
    corners,
    params,
    label: str,
    quiet: bool = False,
    *,
    rig: RigOptions | None = None,
    log: MachineLog | None = None,
) -> RunResult:
    gen = iter_run(frames, corners, params, rig=rig, log=log)
    with tqdm(
        total=len(frames), desc=label, unit="frame", file=sys.stderr, disable=quiet, leave=False
    ) as bar:
        return drain(gen, lambda done, _: bar.update(done - bar.n))


def print_summary(a: Analysis, out: Path | None, command: str = "analyze") -> None:
    fit = a.fit
    for note in analysis_warnings(a):
        print(f"paperstrain {command}: warning: {note}", file=sys.stderr)
    print(
        f"frames {a.n_frames}, grid {a.grid_shape[0]} x {a.grid_shape[1]} dots, "
        f"{int(a.valid[0].sum())} found in frame 0, {int(a.valid[-1].sum())} valid in the last"
    )
    broke = break_frame(a)
    if broke is not None:
        print(
            f"the sample broke (or the grid was lost for good) at frame {broke}: strains "
            f"hold up to frame {broke - 1} (summary.json break_frame)"
        )
    print(
        f"RES {a.scale_px_per_mm:.3f} px/mm (detection {a.first.res_px_per_mm:.3f}), "
        f"dot {a.first.dot_mm:.3f} mm, threshold {a.first.threshold:.4g}"
    )
    print(
        f"final mean strains: Sx {a.strain.mean_x[-1]:+.6f}, Sy {a.strain.mean_y[-1]:+.6f}, "
        f"nu {a.poisson[-1]:.4f}"
    )
    if np.isfinite(fit.intercept):
        print(
            f"Poisson fit over {len(fit.frames)} frames: nu0 = {fit.intercept:.4f} "
            f"(slope {fit.slope:+.3f}, R^2 {fit.r_squared:.3f})"
        )
    if out is not None:
        print(f"results in {out}")


def warn_numbering_gaps(paths, command: str = "analyze") -> None:
    """One stderr line when the file numbers jump: a frame is missing in the middle."""
    gaps = numbering_gaps(paths)
    if gaps:
        before, after, missing = gaps[0]
        more = f" (and {len(gaps) - 1} more gaps)" if len(gaps) > 1 else ""
        print(
            f"paperstrain {command}: warning: {missing} frame(s) missing between {before.name} "
            f"and {after.name}{more}; frame indices follow the files present",
            file=sys.stderr,
        )


@dataclass(frozen=True)
class AnalyzeInputs:
    """``analyze``'s flags, checked: what a run (or a project of it) is made of."""

    frames: FrameSequence
    params: Parameters
    corners: np.ndarray
    roi_record: dict
    rig: RigOptions | None
    log: MachineLog | None
    nodes: tuple[NodeChoice, ...] | None


def analyze_inputs(
    args: argparse.Namespace, command: str = "analyze", then: Callable[[], object] | None = None
) -> AnalyzeInputs:
    """The frames, parameters, ROI and rig of ``analyze``'s flags, each checked.

    Everything is refused here, in one line, before any frame is tracked: frames that
    cannot be listed, a parameter out of range, a malformed flag, no ROI found, a machine
    log that cannot be read. ``then`` runs once the flags are checked and before the ROI
    is looked for (``analyze`` checks its ``--out`` there).
    """
    frames = _frames_of(args, command)
    warn_numbering_gaps(frames.paths, command)
    try:
        params = Parameters(
            args.res,
            args.pitch_mm,
            args.dot_mm,
            args.threshold,
            args.base_m,
            args.min_strain_fraction,
            geometry=args.geometry,
            lens_distortion=args.lens_distortion,
            lens_coefficients=calibrated_lens(
                args.lens_from, args.pitch_mm, frames.frame_shape if args.lens_from else None
            ),
            refine=args.refine,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    nodes = local_nodes(args)  # a malformed --local-node fails before the tracking
    if then is not None:
        then()
    roi = parse_roi(args.roi) if args.roi is not None else None  # "--roi=" is no ROI given
    corners, roi_record = choose_corners(roi, frames)
    options = rig_options(args)
    log = check_rig_inputs(options, len(frames))  # a bad log fails before the tracking too
    return AnalyzeInputs(frames, params, corners, roi_record, options, log, nodes)


def cmd_analyze(args) -> int:
    outputs = output_options(args)
    if args.results is not None:
        if args.save_project is not None:
            raise UsageError(
                "--save-project saves the project of a tracking: leave it out with --results"
            )
        return _remeasure(args, _frames_of(args), outputs)
    project = None
    if args.save_project is not None:
        from napari_paperstrain.cli._project_cmd import check_projectable, project_of

        target = check_projectable(args, args.save_project)  # before any work
    inputs = analyze_inputs(args, then=lambda: checked_out(args.out))
    out = Path(args.out)  # checked by analyze_inputs
    if args.save_project is not None:
        project = project_of(inputs, target)  # the frames fingerprinted as they are read
    frames, options, log, nodes = inputs.frames, inputs.rig, inputs.log, inputs.nodes
    try:
        run = run_with_progress(
            frames, inputs.corners, inputs.params, "analyze", args.quiet, rig=options, log=log
        )
    except CornerError as exc:
        if inputs.roi_record.get("roi_source") != "proposed":
            raise
        rows, cols = inputs.roi_record["roi_proposed_grid"]
        raise UsageError(
            f"no --roi given, and the ROI proposed from the grid ({rows} x {cols} dots) is "
            f"not on the dots the detection finds ({str(exc).split(';')[0]}), as on an "
            "inverted-contrast grid or a pitch of a few px; give --roi Y0,X0,Y1,X1,Y2,X2,Y3,X3"
        ) from None
    if args.strain_axes == "load":
        run = dataclasses.replace(run, analysis=_on_load_axes(run.analysis))
    write_analysis(args, out, run, frames, nodes, inputs.roi_record, outputs=outputs)
    if project is not None:
        save_project(project)
        print(f"project saved to {project.path}")
    return 0


def _on_load_axes(a: Analysis) -> Analysis:
    """``--strain-axes load``: the mean strains, nu and its fit from the mean strain tensor
    rotated onto the principal stretch (the local fields stay along the grid's lines)."""
    angle = grid_load_angle(a.strain)
    if angle is None:
        print(
            "paperstrain analyze: warning: --strain-axes load: no frame strains the sample "
            "by 0.1 %, so the load's direction is unknown; the strains are along the grid",
            file=sys.stderr,
        )
        return a
    mean_x, mean_y = load_axes_strains(a.strain, angle)
    strain = dataclasses.replace(a.strain, mean_x=mean_x, mean_y=mean_y)
    nu = poisson_ratio(mean_x, mean_y)
    fit = fit_poisson(mean_y, nu, a.params.min_strain_fraction)
    return dataclasses.replace(a, strain=strain, poisson=nu, fit=fit)


def write_analysis(
    args: argparse.Namespace,
    out: Path,
    run: RunResult,
    frames: FrameSequence,
    nodes: tuple[NodeChoice, ...] | None,
    roi_record: dict,
    *,
    command: str = "analyze",
    outputs: OutputOptions | None = None,
    extra: Callable[[Path], object] | None = None,
) -> None:
    """``analyze``'s results folder of a run (``watch`` writes the same): ``extra(folder)``
    adds files of its own."""
    analysis = run.analysis
    if nodes is not None:  # a node outside the grid fails before any file is written
        local_curves(analysis, nodes)
    if outputs is not None:
        outputs.check(analysis)
    record = {**roi_record, "lens_from": args.lens_from, "raw_route": frames.raw_route}
    record["strain_axes"] = args.strain_axes
    names = [p.name for p in frames.paths]

    def fill(folder: Path) -> None:
        write_run(folder, run, names, local_nodes=nodes, command=command, outputs=outputs)
        report_geometry(analysis, folder, record)
        if extra is not None:
            extra(folder)

    # As a whole, as `run` does: a failure or a kill leaves the previous results, never a
    # mix of two runs, and no file of an earlier run with other options stays behind.
    replace_dir(out, fill)
    print_summary(analysis, out, command)


def _frame_source(args):
    """The positional frames, or the files of ``--frame-list`` in its order."""
    frame_list = getattr(args, "frame_list", None)
    if frame_list is None:
        if not args.frames:
            raise UsageError("give the folder of the frames, frame files, or --frame-list FILE")
        return args.frames if len(args.frames) > 1 else args.frames[0]
    if args.frames:
        raise UsageError("--frame-list FILE names the frames: give it or the frames, not both")
    return read_frame_list(frame_list)


def _frames_of(args, command: str = "analyze") -> FrameSequence:
    notes: list[str] = []
    try:
        frames = open_sequence(_frame_source(args), args.raw_route, notes=notes)
    except FrameError as exc:
        raise UsageError(str(exc)) from None
    for note in notes:  # the capture times against the names' order
        print(f"paperstrain {command}: warning: {note}", file=sys.stderr)
    return frames


def _remeasure(args, frames, outputs) -> int:
    """``analyze --results DIR``: the stored tracks measured again (workflow._remeasure)."""
    if rig_options(args) is not None or args.local_node:
        raise UsageError(
            "--results measures stored positions again: the plate, machine and "
            "--local-node flags need the tracking; leave them out (or run analyze without "
            "--results)"
        )
    if Path(args.results).resolve() == Path(args.out).resolve():
        raise UsageError("--results and --out are one folder: write the new results elsewhere")
    out = checked_out(args.out)
    tracks = tracks_from_results(args.results, frames[0], base_m=args.base_m)
    analysis = measure(tracks)
    outputs.check(analysis)
    run = RunResult(analysis)
    replace_dir(out, lambda folder: write_run(folder, run, [p.name for p in frames.paths],
                                              outputs=outputs))  # fmt: skip
    print_summary(analysis, out)
    return 0


def checked_out(path: str) -> Path:
    """``--out``, refused before any work unless it can be written as a whole."""
    out = Path(path)
    try:
        check_target(out)
    except ValueError as exc:
        raise UsageError(f"--out: {exc}") from None
    return out


def cmd_demo(args) -> int:
    from napari_paperstrain.engine import synth

    t0 = time.perf_counter()
    out = checked_out(args.out)  # the default, ./paperstrain-demo, may be the user's
    seq = synth.demo_sequence()
    if not args.quiet:
        rows, cols = seq.frames[0].shape
        print(
            f"generated a {len(seq.frames)}-frame tensile sequence ({rows} x {cols} px, rows "
            f"x cols; strain 0 to 4 %, Poisson's ratio {seq.poisson}) in "
            f"{time.perf_counter() - t0:.1f} s"
        )
    params = Parameters(pitch_mm=seq.pitch_mm)
    a = run_with_progress(seq.frames, seq.corners, params, "demo", args.quiet).analysis
    names = [f"demo_{i:03d}" for i in range(len(seq.frames))]
    replace_dir(out, lambda folder: write_run(folder, RunResult(a), names, command="demo"))
    print_summary(a, out, "demo")
    err_y = np.abs(a.strain.mean_y - seq.true_strain_y).max()
    err_x = np.abs(a.strain.mean_x - seq.true_strain_x).max()
    big = np.abs(seq.true_strain_y) >= 0.01
    nu_err = np.abs(a.poisson[big] - seq.poisson).max()
    print("measured vs truth:")
    print(f"  RES        {a.scale_px_per_mm:9.4f} px/mm  truth {seq.res_px_per_mm:.4f}")
    print(f"  dot        {a.first.dot_mm:9.4f} mm     truth {seq.dot_mm:.4f}")
    print(f"  Sy (last)  {a.strain.mean_y[-1]:+9.6f}      truth {seq.true_strain_y[-1]:+.6f}")
    print(f"  Sx (last)  {a.strain.mean_x[-1]:+9.6f}      truth {seq.true_strain_x[-1]:+.6f}")
    print(f"  nu0 (fit)  {a.fit.intercept:9.4f}        truth {seq.poisson:.4f}")
    print(
        f"  max |Sy error| {err_y * 1e6:.1f} microstrain, max |Sx error| {err_x * 1e6:.1f}, "
        f"max |nu error| where Sy >= 1 %: {nu_err:.4f}"
    )
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _creatable(folder: Path) -> bool:
    """Whether ``folder`` is, or can be made, a folder this process writes into."""
    folder = Path(os.path.abspath(folder))
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


def cmd_verify(args) -> int:
    from napari_paperstrain.engine import synth as verify

    t0 = time.perf_counter()
    out = Path(args.out) if args.out else None
    if out is not None and ((out.exists() and not out.is_dir()) or not _creatable(out)):
        # Before minutes of computing, not after them.
        raise UsageError(f"--out {out}: not a folder that can be written; choose another")
    # table1.txt keeps one estimator's layout (the default's under --refine all); the
    # estimators side by side go to their own file, so readers of table1.txt are unchanged.
    main_refine = "correlation" if args.refine == "all" else args.refine
    others = tuple(r for r in REFINES if r != main_refine) if args.refine == "all" else ()
    if args.image:
        if not args.roi:
            raise UsageError("verify --image needs --roi (the 4 corner dots of the image)")
        from napari_paperstrain.engine.io import read_frame

        image = read_frame(args.image)
        corners = parse_roi(args.roi)
        params = Parameters(args.res, args.pitch_mm, args.dot_mm, refine=main_refine)
        rows = verify.table1_from_image(image, corners, params, args.frames)
        extra = verify.table1_estimators(
            args.frames, others, image=image, corners=corners, params=params
        )
    else:
        rows = verify.table1(n_frames=args.frames, refine=main_refine)
        extra = verify.table1_estimators(args.frames, others)
    print(
        f"Std of marker displacement error (px), as Table 1 of the paper, --refine "
        f"{main_refine}; CRB = error / Cramer-Rao bound of one marker's displacement "
        "between two frames"
    )
    print(verify.format_table(rows))
    estimators = None
    if others:
        by_refine = {main_refine: rows[: len(verify.CASES)], **extra}
        by_refine = {r: by_refine[r] for r in REFINES}
        estimators = verify.format_estimators(by_refine)
        print("\nThe three estimators (--refine) and the paper's Table 1, px")
        print(estimators)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "table1.txt", (verify.format_table(rows) + "\n").encode())
        if estimators is not None:
            atomic_write(out / "table1_estimators.txt", (estimators + "\n").encode())
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line, as every other error of the command."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="paperstrain",
        description="Paper strain and Poisson's ratio from photographs of a printed dot grid.",
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    a = sub.add_parser("analyze", help="track a sequence and write strains")
    a.add_argument(
        "frames",
        nargs="*",
        help="a folder of frames (ordered by capture time where the files carry one, else "
        "by name), or frame files in order",
    )
    a.add_argument(
        "--frame-list",
        default=None,
        metavar="FILE",
        help="a text file naming the frames in order, one file a line, relative to its "
        "folder (instead of the frames)",
    )
    add_analyze_options(a)
    a.add_argument(
        "--results",
        metavar="DIR",
        help="measure the positions tracked into results folder DIR again (with --base-m) "
        "instead of tracking: DIR's parameters, ROI and corrections, the first frame only",
    )
    a.add_argument(
        "--strain-axes",
        choices=("grid", "load"),
        default="grid",
        help="mean strains Sx, Sy and nu along the grid's lines (grid, the default), or "
        "on the load's axes (load: the mean strain tensor rotated onto its principal "
        "stretch, for a grid at an angle to the load; local strains stay on the grid)",
    )
    a.add_argument("--out", required=True, metavar="DIR", help="output folder")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    add_output_arguments(a)
    a.add_argument(
        "--save-project",
        default=None,
        metavar="P.json",
        help="also save the project of this run (a new file; run, batch and napari open it)",
    )
    a.set_defaults(func=cmd_analyze)
    d = sub.add_parser("demo", help="analyse a built-in tensile sequence with known truth")
    d.add_argument(
        "--out",
        default="paperstrain-demo",
        metavar="DIR",
        help="output folder (./paperstrain-demo)",
    )
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_demo)
    v = sub.add_parser("verify", help="reproduce Table 1 of the paper on generated sequences")
    v.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="also write the table to DIR/table1.txt (and, with --refine all, the "
        "estimators side by side to DIR/table1_estimators.txt)",
    )
    v.add_argument("--frames", type=_at_least_two, default=6, help="frames per sequence (6)")
    v.add_argument(
        "--image",
        default=None,
        metavar="FILE",
        help="move this photograph instead of a generated paper (needs --roi)",
    )
    _add_grid_flags(v, "row,col of the 4 corner dots of --image, around the ROI", " of --image")
    v.add_argument(
        "--refine",
        choices=("all", *REFINES),
        default="all",
        help="the estimator of tracked markers (as analyze --refine); all (default): "
        "Table 1 with correlation, then the five motions with each of the three side by "
        "side with the paper's figures (three times as long)",
    )
    v.set_defaults(func=cmd_verify)
    add_project_commands(sub)
    add_programme_commands(sub)
    from napari_paperstrain.cli._project_cmd import add_project_command  # it uses this module

    add_project_command(sub)
    from napari_paperstrain.cli._watch import add_watch_command  # it reuses this module

    add_watch_command(sub, a)
    return p


def add_analyze_options(parser: argparse.ArgumentParser) -> None:
    """Every flag of ``analyze`` but its frames, ``--out`` and ``--quiet``."""
    _add_grid_flags(
        parser,
        "row,col of the 4 corner dots in the first frame, around the ROI (default: the "
        "largest complete grid rectangle, recorded in summary.json)",
    )
    parser.add_argument(
        "--threshold",
        type=_finite_number,
        default=None,
        metavar="T",
        help="threshold on the filtered image (default: automatic)",
    )
    parser.add_argument(
        "--base-m", type=int, default=2, metavar="M", help="strain base of 2M pitches (2)"
    )
    parser.add_argument(
        "--min-strain-fraction",
        type=float,
        default=0.3,
        help="Poisson fit over frames with |Sy| >= this * max |Sy| (0.3)",
    )
    parser.add_argument(
        "--raw-route",
        choices=("auto", "linear", "mosaic", "balanced"),
        default="auto",
        help="camera RAW to grey: LibRaw's bilinear demosaic (linear); the same filter "
        "applied to the Bayer mosaic directly, equal to 2.5e-5 and 3 times faster to read "
        "(mosaic); the photosites balanced on the paper and one binomial filter, free of "
        "the colour filter's 2-px pattern that sharp dots lock onto, as fast (balanced); "
        "auto (default): balanced where mosaic gives the first frame as linear does, "
        "linear otherwise (mosaic and balanced: Bayer sensors only)",
    )
    parser.add_argument(
        "--refine",
        choices=REFINES,
        default="correlation",
        help="how each tracked marker is measured in frames 1 on: its frame-0 subset (dot "
        "and paper) matched by subset correlation, the dot's position where that fails "
        "(correlation, default); the dot template alone (dots); the "
        "paper's elliptic paraboloid on the dot filter's maximum (paraboloid)",
    )
    add_machine_arguments(parser)
    add_geometry_arguments(parser)


def _add_grid_flags(parser: argparse.ArgumentParser, roi_help: str, of: str = "") -> None:
    """``--roi``, ``--res``, ``--pitch-mm`` and ``--dot-mm`` (``of``: whose, in the help)."""
    parser.add_argument("--roi", default=None, metavar="Y0,X0,Y1,X1,Y2,X2,Y3,X3", help=roi_help)
    parser.add_argument(
        "--res",
        type=float,
        default=None,
        metavar="PX_PER_MM",
        help=f"resolution{of} in px/mm (default: estimated from the grid)",
    )
    parser.add_argument("--pitch-mm", type=float, default=1.0, help=f"dot pitch{of} in mm (1.0)")
    parser.add_argument(
        "--dot-mm",
        type=float,
        default=None,
        metavar="D",
        help=f"dot diameter{of} in mm (default: estimated)",
    )


def _at_least_two(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number of frames, 2 or more")
    return value


_NEGATIVE_VALUE = re.compile(r"-(?:[0-9.]|inf|nan)", re.IGNORECASE)


def _joined_negative_values(argv: list[str]) -> list[str]:
    """``--roi -50,0,...`` as ``--roi=-50,0,...``: argparse takes a value starting with '-'
    for an option unless it is one plain number; no flag of ours starts with a digit."""
    out: list[str] = []
    for arg in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and _NEGATIVE_VALUE.match(arg):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``paperstrain`` console script."""
    parser = build_parser()
    args = parser.parse_args(_joined_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return args.func(args)
    except (UsageError, FrameError, ValueError, OSError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        # Under the lock: a RAW frame decoding in the prefetch thread meanwhile has fd 2
        # pointed at the null device (LibRaw's own messages), which would swallow the line.
        with STDERR_LOCK:
            print(f"paperstrain {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"paperstrain {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
