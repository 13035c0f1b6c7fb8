"""``paperstrain programme`` and ``paperstrain report``: a lab's test programme and reports.

``programme FILE`` reads a programme file (one specimen per row: project, id, MD or CD,
grammage, ...; :mod:`napari_paperstrain.workflow._programme`), runs every specimen's
project as ``batch`` does (dask.distributed; results current are not rerun), and writes
``programme_specimens.csv``, ``programme_summary.csv`` (mean, SD, CoV and 95 % confidence
interval per direction) and ``programme_report.html`` into ``--out DIR``.

``report RESULTS_DIR`` writes one analysis's self-contained HTML report from its result
files alone.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from napari_paperstrain.cli._project import run_projects
from napari_paperstrain.workflow import (
    DEFAULT_LEVELS,
    ProgrammeError,
    Specimen,
    direction_statistics,
    poisson_name,
    read_programme,
    specimen_properties,
    write_analysis_report,
    write_programme_report,
    write_programme_tables,
)

__all__ = ["add_programme_commands", "programme_rows"]

#: The programme report's file in ``--out DIR``.
PROGRAMME_REPORT = "programme_report.html"


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number, 1 or more")
    return value


def _levels(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        values = ()
    if not values or not all(0 < v <= 1 for v in values):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give comma-separated fractions in (0, 1] of the largest strain"
        )
    return values


def add_programme_commands(sub: argparse._SubParsersAction) -> None:
    """Add the ``programme`` and ``report`` subcommands to the ``paperstrain`` parser."""
    p = sub.add_parser(
        "programme", help="run a test programme's specimens and report per direction (MD, CD)"
    )
    p.add_argument("file", help="the programme file (CSV: project, specimen, direction, ...)")
    p.add_argument(
        "--out", default=None, metavar="DIR", help="tables and report (<file>.results beside it)"
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="worker processes of the local dask cluster (2); not with --scheduler",
    )
    p.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="an existing dask scheduler"
    )
    p.add_argument("--no-report", action="store_true", help="the two CSV tables only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_programme)
    r = sub.add_parser("report", help="write an analysis's HTML report from its results folder")
    r.add_argument("results", metavar="RESULTS_DIR", help="a results folder")
    r.add_argument(
        "--out", default=None, metavar="FILE", help="the HTML file (RESULTS_DIR/report.html)"
    )
    r.add_argument(
        "--levels",
        type=_levels,
        default=DEFAULT_LEVELS,
        metavar="F,F,...",
        help="strain levels of the profiles and maps, fractions of the largest (0.25,0.5,0.75,1)",
    )
    r.set_defaults(func=cmd_report)


def _row(s: Specimen, results: Path, run: dict) -> dict:
    row = {
        "specimen": s.specimen,
        "direction": s.direction,
        "project": str(s.project),
        "results": str(results),
        "grammage_g_m2": s.grammage_g_m2,
        "width_mm": s.width_mm,
        "thickness_mm": s.thickness_mm,
        "conditioning": s.conditioning,
        "notes": s.notes,
        "status": "ok" if run["status"].startswith("ok") else run["status"],
        "poisson_name": poisson_name(s.direction),
        "force_note": "",
    }
    if row["status"] != "ok":
        return row
    try:
        row |= specimen_properties(s, results)
    except (ProgrammeError, ValueError, OSError) as exc:
        row["status"] = f"FAILED: {exc}"
    return row


def programme_rows(
    specimens: list[Specimen], targets: dict[Path, Path], runs: dict[Path, dict]
) -> list[dict]:
    """Each specimen's row of ``programme_specimens.csv``, from its run and results."""
    return [_row(s, targets[s.project], runs[s.project]) for s in specimens]


def _say_specimen(r: dict) -> None:
    if r["status"] != "ok":
        print(f"{r['specimen']}  {r['direction']}  {r['status']}")
        return
    nu = r.get("nu0")
    parts = [f"{poisson_name(r['direction'])} at zero strain {nu:.4f}" if nu is not None else ""]
    if r.get("tensile_strength_kn_m") is not None:
        parts.append(f"tensile index {r['tensile_index_nm_g']:.4g} N m/g")
        parts.append(f"stretch {r['stretch_at_break_pct']:.3g} %")
    else:
        parts.append(r["force_note"])
    print(f"{r['specimen']}  {r['direction']}  ok  " + ", ".join(p for p in parts if p))


def _say_statistic(s: dict) -> None:
    if s["mean"] is None:
        print(f"{s['direction']}  {s['property']}: no values")
        return
    unit = f" {s['unit']}" if s["unit"] else ""
    line = f"{s['direction']}  {s['property']}: mean {s['mean']:.4g}{unit}"
    if s["sd"] is not None:
        cov = f", CoV {s['cov_pct']:.3g} %" if s["cov_pct"] is not None else ""
        line += f", SD {s['sd']:.3g}{cov}, 95 % CI [{s['ci95_low']:.4g}, {s['ci95_high']:.4g}]"
    print(f"{line} (n = {s['n']})")


#: Specimens per direction that ISO 1924-2 and TAPPI T494 ask for.
MIN_SPECIMENS = 10


def _warn_programme(specimens: list[Specimen]) -> None:
    """One stderr line per departure from the standard's test plan (the results still hold)."""
    for direction in ("MD", "CD"):
        n = sum(s.direction == direction for s in specimens)
        if 0 < n < MIN_SPECIMENS:
            print(
                f"paperstrain programme: warning: {n} {direction} specimens; ISO 1924-2 asks "
                f"for at least {MIN_SPECIMENS} per direction",
                file=sys.stderr,
            )
    conditioning = sorted({s.conditioning for s in specimens})
    if len(conditioning) > 1:
        print(
            "paperstrain programme: warning: the specimens were conditioned differently "
            f"({'; '.join(c or '(none given)' for c in conditioning)}): the statistics pool them",
            file=sys.stderr,
        )


def _out_dir(args: argparse.Namespace) -> Path:
    out = Path(args.out) if args.out else Path(args.file).with_suffix(".results")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder; give a folder")
    return out


def cmd_programme(args: argparse.Namespace) -> int:
    """``paperstrain programme FILE [--out DIR] [--workers N] [--scheduler ADDRESS]``."""
    if args.scheduler and args.workers is not None:
        raise ValueError(
            "--workers sets the size of the local cluster, but an existing scheduler "
            "(--scheduler) brings its own workers: give one of the two"
        )
    t0 = time.perf_counter()
    programme = read_programme(args.file)
    out = _out_dir(args)
    specimens = list(programme.specimens)
    targets, runs = run_projects(
        [str(s.project) for s in specimens], None, args.scheduler, args.workers, quiet=args.quiet
    )
    rows = programme_rows(specimens, targets, runs)
    summary = direction_statistics(rows)
    _warn_programme(specimens)
    for r in rows:
        _say_specimen(r)
    for s in summary:
        _say_statistic(s)
    written = write_programme_tables(out, rows, summary)
    if not args.no_report:
        try:
            title = f"paperstrain programme: {Path(args.file).name}"
            written.append(
                write_programme_report(out / PROGRAMME_REPORT, rows, summary, title=title)
            )
        except ImportError:
            print(
                f"paperstrain programme: matplotlib is not installed: {PROGRAMME_REPORT} "
                "skipped (pip install matplotlib)",
                file=sys.stderr,
            )
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"results in {out}: " + ", ".join(p.name for p in written))
    print(
        f"{len(rows) - failed} of {len(rows)} specimens done, {failed} failed "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    return 1 if failed else 0


def cmd_report(args: argparse.Namespace) -> int:
    """``paperstrain report RESULTS_DIR [--out FILE] [--levels F,F,...]``."""
    path = write_analysis_report(args.results, args.out, levels=args.levels)
    print(f"report in {path}")
    return 0
