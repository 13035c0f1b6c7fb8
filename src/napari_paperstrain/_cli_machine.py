"""``paperstrain analyze`` options for the reference plates and the testing machine.

:func:`add_machine_arguments` adds optional flags; :func:`apply_machine` runs after the
sample's tracking and before any result is written (the camera's motion must be removed
before displacements and strains are computed), and :func:`write_machine_results` adds its
files once the standard ones are written. Without these flags ``analyze`` is unchanged.

Added to ``strain.csv`` (after the standard columns, only with the flags that give them):
``camera_dy_px``, ``camera_dx_px``, ``camera_rotation_deg`` (fixed plate: the camera motion
removed, at the sample's centre), ``jaw_mm`` (moving plate: its travel away from the sample),
``time_s`` (image time from the first frame), ``machine_time_s``, ``force_n``,
``crosshead_mm`` and ``stress_mpa`` (machine log). With a fixed plate the marker positions of
``markers.csv`` are in the first frame's camera. New files: ``plates.npz`` (corners per
frame), ``sync.json``, ``tensile.json``, ``sync.png``, ``force_strain.png`` and, with a log,
``local_strain_force.csv`` (the local strains of the ``--local-node`` nodes per frame, with
the force: :data:`~._machine_results.LOCAL_COLUMNS`).

The flags become a :class:`RigOptions` (:func:`rig_options`), which :func:`apply_rig` runs:
``paperstrain run`` and napari's plates step build the same options from a project or from
their controls, so all three give the same results from the same settings.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ._machine_results import write_machine_results
from .engine.local_strain import NodeChoice
from .engine.machine import read_machine_log
from .engine.pipeline import Analysis
from .engine.plates import PlateTracker
from .engine.rig import RigResult, named_regions, run_rig, sequence_times

__all__ = [
    "MachineOptionError",
    "RigOptions",
    "add_machine_arguments",
    "apply_machine",
    "apply_rig",
    "local_nodes",
    "plate_tracker",
    "rig_options",
    "write_machine_results",
]

_USED = ("fixed_plate", "moving_plate", "machine_log", "frame_interval")
#: Plate regions: (r0, c0, r1, c1), or four (row, col) vertices.
Region = tuple[float, float, float, float] | tuple[tuple[float, float], ...]


class MachineOptionError(ValueError):
    """A plate or machine flag is malformed or missing; one line naming the flag."""


@dataclass(frozen=True)
class RigOptions:
    """The plate and machine settings of one analysis, as ``analyze``'s flags give them.

    Immutable and compared by value, so that napari can tell whether the plates applied
    to the results on screen are still those its controls show.

    Attributes
    ----------
    fixed_region, moving_region : Region or None
        ``--fixed-plate``, ``--moving-plate``: (r0, c0, r1, c1) or four (row, col) vertices.
    pattern : (int, int) or None
        ``--plate-pattern`` (None: the largest board in each region).
    motion : {'rigid', 'similarity', 'affine'}
        ``--plate-motion``.
    square_mm : float or None
        ``--plate-square-mm``.
    log_path : Path or None
        ``--machine-log``.
    log_columns : dict or None
        ``--log-columns`` as ``{"time": ..., "force": ..., "crosshead": ...}`` (names or
        0-based indices).
    frame_interval_s : float or None
        ``--frame-interval`` (None: EXIF capture times).
    time_shift_s : float or None
        ``--time-shift`` (None: found from the moving plate).
    width_mm, thickness_mm, clamp_length_mm : float or None
        The specimen (None: the log's header).
    """

    fixed_region: Region | None = None
    moving_region: Region | None = None
    pattern: tuple[int, int] | None = None
    motion: Literal["rigid", "similarity", "affine"] = "rigid"
    square_mm: float | None = None
    log_path: Path | None = None
    log_columns: dict[str, str | int] | None = None
    frame_interval_s: float | None = None
    time_shift_s: float | None = None
    width_mm: float | None = None
    thickness_mm: float | None = None
    clamp_length_mm: float | None = None

    def sync_settings(self) -> dict[str, float | None]:
        """The keywords of :func:`~.engine.rig.with_machine_log` these options set."""
        return {
            "time_shift_s": self.time_shift_s,
            "width_mm": self.width_mm,
            "thickness_mm": self.thickness_mm,
            "clamp_length_mm": self.clamp_length_mm,
        }

    def applies(self) -> bool:
        """Whether these options change the results at all (as for ``analyze``: a plate,
        a log or a frame interval; the other settings only tune those)."""
        active = (self.fixed_region, self.moving_region, self.log_path, self.frame_interval_s)
        return any(v is not None for v in active)


def add_machine_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the plate and machine-log flags to the ``analyze`` parser (all optional)."""
    g = parser.add_argument_group("reference plates and testing machine (section 2.5)")
    box = "R0,C0,R1,C1"
    g.add_argument(
        "--fixed-plate",
        metavar=box,
        help="region of the plate on the still jaw "
        "(row,col of two opposite corners, or 8 values: 4 vertices); removes the "
        "camera's motion",
    )
    g.add_argument(
        "--moving-plate",
        metavar=box,
        help="region of the plate on the moving jaw; "
        "gives the jaw travel that synchronises the machine log",
    )
    g.add_argument(
        "--plate-pattern",
        metavar="ROWS,COLS",
        help="inner corners of the plates' chessboard (default: the largest board in each region)",
    )
    g.add_argument(
        "--plate-motion",
        choices=("rigid", "similarity", "affine"),
        default="rigid",
        help="camera motion removed (rigid: turn and shift; similarity adds a "
        "zoom, for a camera moving along its axis)",
    )
    g.add_argument(
        "--plate-square-mm",
        type=float,
        metavar="MM",
        help="printed square of the plates: jaw travel scaled on the plate itself "
        "(default: the sample's RES)",
    )
    g.add_argument(
        "--machine-log",
        metavar="FILE",
        help="testing-machine export (Zwick, "
        "Instron, MTS or plain CSV): force per frame, sync, ISO 1924-2",
    )
    g.add_argument(
        "--log-columns",
        metavar="TIME,FORCE,CROSSHEAD",
        help="the log's columns by name or 0-based index, when they are not recognised",
    )
    g.add_argument(
        "--frame-interval",
        type=float,
        metavar="S",
        help="seconds between frames, for frames without EXIF capture times",
    )
    g.add_argument(
        "--time-shift",
        type=float,
        metavar="S",
        help="image time + S = machine time, when known (default: found from the moving plate)",
    )
    g.add_argument("--width-mm", type=float, help="specimen width (default: the log's header)")
    g.add_argument(
        "--thickness-mm",
        type=float,
        help="specimen thickness, for stress and modulus (default: the log's header)",
    )
    g.add_argument(
        "--clamp-length-mm", type=float, help="initial test length (default: the log's header)"
    )
    g.add_argument(
        "--local-node",
        action="append",
        metavar="ROW,COL",
        help="grid node (0-based, as grid_row,grid_col of markers.csv) whose local strains "
        "are plotted against force and written to local_strain_force.csv; R0,C0,R1,C1 for "
        "the mean over a region, 'centre' or 'max' (largest final eyy); repeatable "
        "(default: centre and max; needs --machine-log)",
    )


def _numbers(flag: str, text: str, counts: tuple[int, ...], example: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        values = []
    if len(values) not in counts:
        want = " or ".join(str(c) for c in counts)
        raise MachineOptionError(
            f"{flag} {text!r}: give {want} comma-separated numbers, e.g. {flag} {example}"
        )
    return values


def _region(flag: str, text: str | None):
    if text is None:
        return None
    v = _numbers(flag, text, (4, 8), "20,30,120,260")
    # Tuples, not arrays: options are compared by value (RigOptions).
    return tuple(v) if len(v) == 4 else tuple(zip(v[0::2], v[1::2], strict=True))


def _whole_numbers(
    flag: str, text: str, counts: tuple[int, ...], example: str, least: int
) -> list[int]:
    """Comma-separated integers >= ``least``, parsed as integers: a float parse would take
    "inf" or "nan", which no node or board count can be, and "1e3", which is no integer."""
    cells = [v.strip() for v in text.replace(";", ",").split(",") if v.strip()]
    if len(cells) not in counts:
        want = " or ".join(str(c) for c in counts)
        raise MachineOptionError(
            f"{flag} {text!r}: give {want} comma-separated whole numbers, e.g. {flag} {example}"
        )
    try:
        values = [int(v) for v in cells]
    except ValueError:
        values = []
    if len(values) != len(cells) or any(v < least for v in values):
        raise MachineOptionError(
            f"{flag} {text!r}: give whole numbers >= {least}, e.g. {flag} {example}"
        )
    return values


def _pattern(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    rows, cols = _whole_numbers("--plate-pattern", text, (2,), "7,9", 2)
    return rows, cols


def _log_columns(text: str | None) -> dict[str, str | int]:
    if text is None:
        return {}
    cells = [c.strip() for c in text.split(",")]
    if len(cells) != 3 or not all(cells):
        raise MachineOptionError(
            f"--log-columns {text!r}: give TIME,FORCE,CROSSHEAD column names or indices"
        )
    keys = ("time", "force", "crosshead")
    return {k: int(c) if c.isdigit() else c for k, c in zip(keys, cells, strict=True)}


def _node(text: str) -> NodeChoice:
    word = text.strip().lower()
    if word in ("centre", "center", "max"):
        return NodeChoice("max" if word == "max" else "centre")
    v = _whole_numbers("--local-node", text, (2, 4), "3,4 (0-based)", 0)
    return NodeChoice.node(*v) if len(v) == 2 else NodeChoice.region(*v)


def local_nodes(args: argparse.Namespace) -> tuple[NodeChoice, ...] | None:
    """``--local-node`` as node choices; None when not given (the default nodes).

    Raises
    ------
    MachineOptionError
        A malformed node, or nodes without a machine log (there is no force to plot them
        against).
    """
    given = getattr(args, "local_node", None)
    if not given:
        return None
    if getattr(args, "machine_log", None) is None:
        raise MachineOptionError(
            "--local-node needs --machine-log: local strains are written against its force"
        )
    return tuple(_node(text) for text in given)


def rig_options(args: argparse.Namespace) -> RigOptions | None:
    """``analyze``'s plate and machine flags as options; None when none of them applies.

    Raises
    ------
    MachineOptionError
        A malformed flag, named.
    """
    if not any(getattr(args, k, None) is not None for k in _USED):
        return None
    return RigOptions(
        fixed_region=_region("--fixed-plate", args.fixed_plate),
        moving_region=_region("--moving-plate", args.moving_plate),
        pattern=_pattern(args.plate_pattern),
        motion=args.plate_motion,
        square_mm=args.plate_square_mm,
        log_path=None if args.machine_log is None else Path(args.machine_log),
        log_columns=_log_columns(args.log_columns) or None,
        frame_interval_s=args.frame_interval,
        time_shift_s=args.time_shift,
        width_mm=args.width_mm,
        thickness_mm=args.thickness_mm,
        clamp_length_mm=args.clamp_length_mm,
    )


def apply_rig(
    frames: Sequence[np.ndarray],
    analysis: Analysis,
    options: RigOptions,
    paths: Sequence[str | os.PathLike[str]] | None = None,
    plates: PlateTracker | None = None,
) -> tuple[Analysis, RigResult]:
    """Plates, compensation and machine log as ``options`` ask (:func:`~.engine.rig.run_rig`).

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        The frames ``analysis`` was tracked in (read once more for the plates, unless
        ``plates`` followed them during the tracking).
    analysis : Analysis
        The markers as tracked, with no camera motion removed yet.
    options : RigOptions
    paths : sequence of path-like, optional
        The frame files, for their EXIF capture times (not needed with a frame interval).
    plates : PlateTracker, optional
        :func:`plate_tracker`'s, fed every frame by the analysis.

    Returns
    -------
    analysis : Analysis
        Camera motion removed when a fixed plate is given.
    rig : RigResult
    """
    log = None
    if options.log_path is not None:
        log = read_machine_log(options.log_path, columns=options.log_columns)
    times = source = None
    if log is not None or options.frame_interval_s is not None:
        if options.frame_interval_s is not None:
            paths = paths or [""] * len(frames)  # only their number counts
        times, source = sequence_times(paths, options.frame_interval_s)
    rig = run_rig(
        frames,
        analysis,
        fixed_region=options.fixed_region,
        moving_region=options.moving_region,
        pattern=options.pattern,
        motion=options.motion,
        square_mm=options.square_mm,
        times=times,
        time_source=source,
        log=log,
        **options.sync_settings(),
        tracks=None if plates is None else plates.tracks(),
    )
    return rig.analysis, rig


def check_rig_inputs(options: RigOptions | None, n_frames: int) -> None:
    """Read the machine log and check the frame interval before the tracking.

    So that a missing log, a bad column or a bad interval fails in seconds rather than
    after the whole sequence was tracked (:func:`apply_rig` reads them again then). EXIF
    capture times are left to :func:`apply_rig`: reading them means opening every frame.
    """
    if options is None or not options.applies():
        return
    if options.log_path is not None:
        read_machine_log(options.log_path, columns=options.log_columns)
    if options.frame_interval_s is not None:
        sequence_times([""] * n_frames, options.frame_interval_s)


def plate_tracker(options: RigOptions | None, n_frames: int) -> PlateTracker | None:
    """The plates of ``options`` to follow while the sequence is analysed, or None.

    Pass its ``step`` as ``iter_analyze``'s ``on_frame`` and the tracker to
    :func:`apply_rig`: the plates then cost no second read of the frames.
    """
    if options is None or not options.applies():
        return None
    regions = named_regions(options.fixed_region, options.moving_region)
    if not regions:
        return None
    return PlateTracker(list(regions.values()), options.pattern, n_frames, list(regions))


def apply_machine(
    options: RigOptions | None, frames, analysis: Analysis, plates: PlateTracker | None = None
) -> tuple[Analysis, RigResult | None]:
    """Plates, compensation and machine log for ``analyze``, as its flags ask.

    ``options``: :func:`rig_options` of the flags. Returns the analysis to write (camera
    motion removed with ``--fixed-plate``) and the rig's result, or the analysis unchanged
    and None when no plate or log flag is given. ``plates``: :func:`plate_tracker`'s, when
    it followed the plates during the analysis.
    """
    if options is None:
        return analysis, None
    return apply_rig(frames, analysis, options, getattr(frames, "paths", None), plates)
