"""``paperstrain analyze``'s flags for the plates and the testing machine, as RigOptions.

:func:`add_machine_arguments` adds the flags, :func:`rig_options` turns them into the
:class:`~._rig_options.RigOptions` that :func:`~._rig_options.apply_rig` runs, and
:func:`local_nodes` reads ``--local-node``. A malformed flag is a one-line
:class:`~._rig_options.MachineOptionError` naming it, raised before any frame is tracked.
"""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Callable
from pathlib import Path

import numpy as np

from napari_paperstrain.engine.strain import NodeChoice
from napari_paperstrain.workflow import MachineOptionError, OutputOptions, RigOptions

__all__ = [
    "add_machine_arguments",
    "add_output_arguments",
    "local_nodes",
    "output_options",
    "rig_options",
]

# The flags that make the rig apply at all (the others refine it).
_USED = ("fixed_plate", "moving_plate", "machine_log", "frame_interval")


def _number(accept: Callable[[float], bool], wanted: str) -> Callable[[str], float]:
    """An argparse ``type``: a finite number that ``accept`` takes, else one line."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not (np.isfinite(value) and accept(value)):
            raise argparse.ArgumentTypeError(f"{text!r}: give {wanted}")
        return value

    return parse


_positive = _number(lambda v: v > 0, "a number above 0")  # a length
# A time shift: over 1e9 s (31 years) no clock is that far off, and 1e308 s was printed
# with 300 digits.
_finite = _number(lambda v: abs(v) <= 1e9, "a number of seconds, up to 1e9")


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
        type=_positive,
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
        "--log-segment",
        choices=("first", "last"),
        help="where the log's time runs backwards (a reset, two runs in one file): keep "
        "the rows before the first reset or after the last one (default: refuse the log)",
    )
    g.add_argument(
        "--frame-interval",
        type=float,
        metavar="S",
        help="seconds between frames, for frames without EXIF capture times",
    )
    g.add_argument(
        "--time-shift",
        type=_finite,
        metavar="S",
        help="image time + S = machine time, when known (default: found from the moving plate)",
    )
    g.add_argument("--width-mm", type=_positive, help="specimen width (default: the log's header)")
    g.add_argument(
        "--thickness-mm",
        type=_positive,
        help="specimen thickness, for stress and modulus (default: the log's header)",
    )
    g.add_argument(
        "--clamp-length-mm", type=_positive, help="initial test length (default: the log's header)"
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
        log_segment=args.log_segment,
        width_mm=args.width_mm,
        thickness_mm=args.thickness_mm,
        clamp_length_mm=args.clamp_length_mm,
    )


def add_output_arguments(parser: argparse.ArgumentParser, gauges: bool = True) -> None:
    """``--static-frames``, ``--export`` (and ``--gauge``): results beyond the standard files."""
    g = parser.add_argument_group("noise floor, gauges and exports")
    g.add_argument(
        "--static-frames",
        type=int,
        metavar="N",
        help="the first N frames show the sample at rest (3 or more): its noise floor in "
        "summary.json and the strain's uncertainty in strain.csv",
    )
    g.add_argument(
        "--export",
        metavar="h5,vtk",
        help="the full fields also as fields.h5 (HDF5, needs h5py) and/or fields.pvd with "
        "vtk/ (ParaView)",
    )
    if gauges:
        g.add_argument(
            "--gauge",
            action="append",
            metavar="R1,C1:R2,C2",
            help="a virtual extensometer between two grid nodes (0-based, as markers.csv): "
            "its strain per frame in gauges.csv; repeatable",
        )


def _gauge(text: str) -> tuple[int, int, int, int]:
    ends = text.split(":")
    if len(ends) != 2:
        raise MachineOptionError(f"--gauge {text!r}: give R1,C1:R2,C2, e.g. --gauge 0,3:6,3")
    a = _whole_numbers("--gauge", ends[0], (2,), "0,3:6,3", 0)
    b = _whole_numbers("--gauge", ends[1], (2,), "0,3:6,3", 0)
    return a[0], a[1], b[0], b[1]


def output_options(args: argparse.Namespace) -> OutputOptions:
    """``--static-frames``, ``--export`` and ``--gauge`` as options (malformed: one line)."""
    export = tuple(v.strip().lower() for v in (args.export or "").split(",") if v.strip())
    if bad := [v for v in export if v not in ("h5", "vtk")]:
        raise MachineOptionError(f"--export {bad[0]!r}: give h5, vtk or h5,vtk")
    if "h5" in export and importlib.util.find_spec("h5py") is None:
        raise MachineOptionError(
            "--export h5 needs h5py: pip install 'napari-paperstrain[export]' (or --export vtk)"
        )
    n = args.static_frames
    if n is not None and n < 3:
        raise MachineOptionError(f"--static-frames {n}: give 3 or more frames at rest")
    gauges = tuple(_gauge(t) for t in getattr(args, "gauge", None) or ())
    return OutputOptions(static_frames=n, export=export, gauges=gauges)
