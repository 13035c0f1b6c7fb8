"""``paperstrain project new|show|set``: make, inspect and edit projects without napari.

``project new`` takes every flag of ``analyze`` (the ROI found automatically when
``--roi`` is not given, the rig's flags included) and writes the project ``analyze`` would
have run, checked as ``analyze`` checks its flags and the first frame's grid; ``run`` and
``batch`` of it give ``analyze``'s files, and napari opens it as one saved there. ``project
show`` prints a project (``--json`` for scripts), ``project set`` edits one in place
(:func:`~napari_paperstrain.project.edit_project`: checked first, written atomically, left
as it was on any error).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np

from napari_paperstrain.cli._main import (
    AnalyzeInputs,
    UsageError,
    add_analyze_options,
    analyze_inputs,
    parse_roi,
)
from napari_paperstrain.engine import setup_first_frame
from napari_paperstrain.project import (
    CONTROL_DECIMALS,
    CURRENT,
    PARAMETER_FIELDS,
    Project,
    edit_project,
    estimate_parameters,
    new_project,
    parameter_value,
    project_summary,
    rig_record,
    save_project,
)

__all__ = ["add_project_command", "check_projectable", "project_of"]


_ESTIMATE = (
    "store RES, dot size and threshold as the engine finds them on frame 0, rounded as "
    "napari shows them before it tracks, so that napari opens the project with these very values "
    "(default: stored as auto and estimated by each run, the mm scaled by the grid's "
    "spacing, as analyze does)"
)


def add_project_command(sub: argparse._SubParsersAction) -> None:
    """Add ``project new``, ``project show`` and ``project set`` to the ``paperstrain`` parser."""
    p = sub.add_parser("project", help="make, show or edit a project file without napari")
    cmds = p.add_subparsers(dest="project_command", required=True, parser_class=type(p))
    n = cmds.add_parser("new", help="write the project analyze would run (nothing is tracked)")
    n.add_argument("frames", nargs="+", help="a folder of frames, or frame files in order")
    add_analyze_options(n)
    n.add_argument("-o", "--out", required=True, metavar="P.json", help="the project file")
    n.add_argument("--notes", default="", help="free text kept with the project")
    n.add_argument("--force", action="store_true", help="replace an existing project file")
    n.add_argument("--estimate", action="store_true", help=_ESTIMATE)
    n.set_defaults(func=cmd_new, command="project new")
    s = cmds.add_parser("show", help="print a project: frames, ROI, parameters, results")
    s.add_argument("project", help="a project file")
    s.add_argument("--json", action="store_true", help="print it as JSON, for scripts")
    s.add_argument(
        "--out", default=None, metavar="DIR", help="its results folder (<project>.results)"
    )
    s.set_defaults(func=cmd_show, command="project show")
    e = cmds.add_parser("set", help="change a project file in place (checked, atomic)")
    e.add_argument("project", help="a project file")
    e.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help=f"a parameter by its name in the file ({', '.join(PARAMETER_FIELDS)}); "
        "VALUE as JSON (22.5, true, null) or auto (estimated); repeatable",
    )
    e.add_argument("--roi", default=None, metavar="Y0,X0,Y1,X1,Y2,X2,Y3,X3", help="new ROI")
    e.add_argument("--notes", default=None, help="replace the notes")
    e.add_argument(
        "--delete-node",
        action="append",
        default=[],
        metavar="R,C",
        help="delete node grid_row,grid_col (a fibre or smudge taken for its dot); repeatable",
    )
    e.add_argument(
        "--place-node",
        action="append",
        default=[],
        metavar="R,C=Y,X",
        help="place node R,C by hand on its dot at row Y, col X px of frame 0 (refined onto "
        "the dot; refused beyond half a pitch or on another node's dot); repeatable",
    )
    e.add_argument(
        "--reset-corrections",
        action="store_true",
        help="drop the deleted and placed nodes first",
    )
    e.add_argument("--estimate", action="store_true", help=_ESTIMATE)
    e.set_defaults(func=cmd_set, command="project set")


def check_projectable(args: argparse.Namespace, path: str, *, replace: bool = False) -> Path:
    """The project file to write for ``analyze``'s flags; refused before any work.

    A project holds what ``run``, ``batch`` and napari apply: RAW frames by the ``auto``
    route, the local curves at the default nodes.
    """
    flag = "--save-project" if args.command == "analyze" else "-o"
    if args.raw_route != "auto":
        raise UsageError(
            f"--raw-route {args.raw_route}: a project reads its frames by the auto route, as "
            "run, batch and napari do; leave --raw-route out to save a project"
        )
    if getattr(args, "local_node", None):
        raise UsageError(
            "--local-node: a project writes the local curves at the default nodes (centre "
            "and max); leave --local-node out to save a project"
        )
    target = Path(os.path.abspath(path))
    if target.is_dir():
        raise UsageError(f"{flag} {path}: is a folder; give the project's file name")
    if target.exists() and not replace:
        more = ", or give --force to replace it" if flag == "-o" else ""
        raise UsageError(
            f"{flag} {path}: the file exists; choose another name, or edit it with "
            f"paperstrain project set{more}"
        )
    if not target.parent.is_dir():
        raise UsageError(f"{flag} {path}: folder {target.parent} does not exist; make it first")
    if not os.access(target.parent, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {path}: folder {target.parent} cannot be written")
    return target


def project_of(inputs: AnalyzeInputs, path: Path, notes: str = "") -> Project:
    """The project (not saved yet) of ``analyze``'s checked inputs, in file ``path``."""
    rig = rig_record(inputs.rig, path.parent)
    frames = inputs.frames.paths
    return new_project(frames, inputs.corners, inputs.params, None, path, notes=notes, rig=rig)


def cmd_new(args: argparse.Namespace) -> int:
    """``paperstrain project new FRAMES... [analyze's flags] -o P.json``."""
    target = check_projectable(args, args.out, replace=args.force)
    inputs = analyze_inputs(args, "project new")
    # The first frame's grid, as the run will set it up: an ROI off the dots or too small
    # for the base is refused now, not at the end of a batch.
    frame0 = np.asarray(inputs.frames[0])
    first = setup_first_frame(frame0, inputs.corners, inputs.params)
    if args.estimate:
        params = estimate_parameters(frame0, inputs.corners, inputs.params, rounded=True)
        inputs = dataclasses.replace(inputs, params=params)
    _warn_rounded(inputs.params)
    project = save_project(project_of(inputs, target, args.notes))
    rows, cols = first.assignment.valid.shape
    if inputs.roi_record.get("roi_source") == "proposed":
        corners = "; ".join(f"{y:.1f},{x:.1f}" for y, x in inputs.corners)
        print(f"ROI proposed from the grid ({rows} x {cols} dots): corners {corners}")
    print(
        f"frames {len(project.frames)}, grid {rows} x {cols} dots, "
        f"{int(first.assignment.valid.sum())} found in frame 0, RES "
        f"{first.res_px_per_mm:.3f} px/mm; project saved to {project.path}"
    )
    return 0


def _warn_rounded(params) -> None:
    """One stderr line per value napari's controls would show rounded."""
    for name, decimals in CONTROL_DECIMALS.items():
        value = getattr(params, name)
        if value is not None and float(f"{value:.{decimals}f}") != value:
            print(
                f"paperstrain project new: warning: {name} {value!r} has more decimals than "
                f"napari shows ({decimals}): opened there, it is rounded and the project's "
                "results go stale until tracked again",
                file=sys.stderr,
            )


def _node(flag: str, text: str, example: str) -> tuple[int, int]:
    cells = [c.strip() for c in text.split(",")]
    try:
        values = [int(c) for c in cells]
    except ValueError:
        values = []
    if len(values) != 2 or min(values) < 0:
        raise UsageError(
            f"{flag} {text!r}: give the node as grid_row,grid_col (whole numbers from 0, as "
            f"in markers.csv), e.g. {flag} {example}"
        )
    return values[0], values[1]


def _placement(text: str) -> tuple[tuple[int, int], tuple[float, float]]:
    example = "3,4=120.5,88.0"
    node, sep, point = text.partition("=")
    try:
        values = [float(v) for v in point.split(",")] if sep else []
    except ValueError:
        values = []
    if len(values) != 2 or not np.isfinite(values).all():
        raise UsageError(
            f"--place-node {text!r}: give R,C=Y,X: the node's grid_row,grid_col and its dot's "
            f"row,col px in frame 0, e.g. --place-node {example}"
        )
    return _node("--place-node", node, example), (values[0], values[1])


def _params(texts: list[str]) -> dict[str, object]:
    values: dict[str, object] = {}
    for text in texts:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise UsageError(
                f"--param {text!r}: give FIELD=VALUE, e.g. --param res_px_per_mm=22.5 "
                f"(fields: {', '.join(PARAMETER_FIELDS)})"
            )
        values[name.strip()] = parameter_value(value)
    return values


def cmd_set(args: argparse.Namespace) -> int:
    """``paperstrain project set P.json [--param F=V] [--roi ...] [--delete-node R,C] ...``."""
    # Every flag parsed before the file is read: a malformed one changes nothing.
    params = _params(args.param)
    roi = parse_roi(args.roi) if args.roi is not None else None
    delete = [_node("--delete-node", t, "5,6") for t in args.delete_node]
    place = [_placement(t) for t in args.place_node]
    report = edit_project(
        args.project,
        params=params,
        roi_corners=roi,
        notes=args.notes,
        delete=delete,
        place=place,
        reset_corrections=args.reset_corrections,
        estimate=args.estimate,
    )
    for message in report.warnings:
        print(f"paperstrain project set: warning: {message}", file=sys.stderr)
    for line in report.placed:
        print(line)
    name = Path(args.project).name
    if report.changed:
        print(f"project {name}: {', '.join(report.changed)} changed; saved")
    else:
        print(f"project {name}: already as given; not written")
    return 0


def _number(value: object, unit: str = "") -> str:
    return (
        "auto" if value is None else f"{value:g}{unit}" if isinstance(value, float) else str(value)
    )


def _text(summary: dict) -> str:
    f, p, c, r = (summary[k] for k in ("frames", "parameters", "corrections", "results"))
    state = "all present and unchanged"
    if f["missing"]:
        state = f"{len(f['missing'])} missing: {', '.join(f['missing'][:3])}"
    elif f["changed"]:
        state = f"{len(f['changed'])} changed since saved: {f['changed'][0]}"
    corners = "; ".join(f"{y:.1f},{x:.1f}" for y, x in summary["roi_corners"])
    params = ", ".join(
        f"{k} {'none' if k == 'lens_coefficients' and v is None else _number(v)}"
        for k, v in p.items()
    )
    deleted = " ".join(f"{a},{b}" for a, b in c["deleted"]) or "none"
    forced = "; ".join(f"{a},{b} at {y:.1f},{x:.1f}" for a, b, y, x in c["forced"]) or "none"
    rig = summary["rig"]
    rig_text = "none"
    if rig is not None:
        rig_text = ", ".join(f"{k} {json.dumps(v)}" for k, v in rig.items() if v is not None)
    done = r["done"]
    ran = ""
    if r["state"] == CURRENT and done:
        nu0 = done.get("nu0")
        nu0 = f"{nu0:.4f}" if isinstance(nu0, float) else "-"
        ran = f" ({done.get('frames')} frames, {done.get('markers')} markers, nu0 {nu0})"
    lines = [
        ("project", f"{summary['project']} (engine {summary['engine_version']}, modified "
                    f"{summary['modified']})"),
        ("frames", f"{f['count']} ({f['first']} to {f['last']} in {f['folder']}); {state}"),
        ("ROI", f"corners {corners}"),
        ("parameters", params),
        ("corrections", f"{len(c['deleted'])} deleted ({deleted}); {len(c['forced'])} placed "
                        f"by hand ({forced})"),
        ("rig", rig_text),
        ("notes", summary["notes"] or "-"),
        ("results", f"{r['state']}: {r['why']}{ran}"),
    ]  # fmt: skip
    return "\n".join(f"{k:<12}{v}" for k, v in lines)


def cmd_show(args: argparse.Namespace) -> int:
    """``paperstrain project show P.json [--json] [--out DIR]``."""
    summary = project_summary(args.project, args.out)
    print(json.dumps(summary, indent=2) if args.json else _text(summary))
    return 0
