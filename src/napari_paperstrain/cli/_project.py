"""``paperstrain run`` and ``paperstrain batch``: saved projects, rerun headless.

``batch`` runs each project as one dask.distributed task (a LocalCluster of processes by
default, or an existing scheduler), so frames are read on the worker and only a few numbers
come back. It is resumable: a project whose results folder holds a ``done.json`` matching
the project as it is now is skipped, and results are written as a whole
(:func:`~napari_paperstrain.project._store.run_project`), so a batch killed at any moment and
started again redoes only the unfinished projects. Projects are given as files, folders
(every project file below them) or glob patterns (:func:`expand_projects`); ``--dry-run``
lists what would run and why, and runs nothing.
"""

from __future__ import annotations

import argparse
import glob
import logging
import math
import os
import sys
import time
import uuid
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tqdm import tqdm

from napari_paperstrain.cli._rig_flags import add_output_arguments, output_options
from napari_paperstrain.project import (
    CURRENT,
    FrameChangedWarning,
    ProjectError,
    load_project,
    results_current,
    results_dir,
    results_status,
    run_project,
)
from napari_paperstrain.workflow import one_line, read_done, write_analysis_report

__all__ = ["DEFAULT_WORKERS", "add_project_commands", "expand_projects", "run_one", "run_projects"]

#: Worker processes of the local cluster: one per core of a small lab PC.
DEFAULT_WORKERS = 2


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, not {value}")
    return value


_REPORT_HELP = "also write report.html (figures of the results) into each results folder"


def add_project_commands(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` and ``batch`` subcommands to the ``paperstrain`` parser."""
    r = sub.add_parser("run", help="rerun a saved project headless and write its results")
    r.add_argument("project", help="a project file saved from napari")
    r.add_argument(
        "--out", default=None, metavar="DIR", help="results folder (<project>.results beside it)"
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--report", action="store_true", help=_REPORT_HELP)
    add_output_arguments(r)
    r.set_defaults(func=cmd_run)
    b = sub.add_parser("batch", help="run many projects in parallel (dask), resumably")
    b.add_argument(
        "projects",
        nargs="+",
        metavar="PROJECT",
        help="project files, folders (every project file below them) or quoted glob "
        "patterns ('lab/*/p.json', 'lab/**/*.json')",
    )
    b.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="an existing dask scheduler, e.g. tcp://host:8786 (default: a local cluster)",
    )
    b.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help=f"worker processes of the local cluster ({DEFAULT_WORKERS}); not with --scheduler",
    )
    b.add_argument(
        "--out-root",
        default=None,
        metavar="DIR",
        help="put each <project>.results in DIR instead of beside its project",
    )
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.add_argument("--report", action="store_true", help=_REPORT_HELP)
    b.add_argument(
        "--dry-run",
        action="store_true",
        help="list each project, whether it would run and why (never run, stale, "
        "current); run nothing",
    )
    b.set_defaults(func=cmd_batch)


def _is_project(path: str) -> bool:
    """Whether a JSON file is meant as a project (its errors are then the batch's to report)."""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
        return head.lstrip().startswith(b"{") and b'"schema_version"' in head
    except OSError:
        return False


def _projects_below(folder: str) -> list[str]:
    found = []
    for root, dirs, files in os.walk(folder):
        # Results folders hold JSON files of their own; hidden ones are temporary.
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not d.endswith(".results"))
        found += [
            os.path.join(root, f)
            for f in sorted(files)
            if f.endswith(".json") and _is_project(os.path.join(root, f))
        ]
    return found


def expand_projects(given: list[str]) -> list[str]:
    """Project files, folders and glob patterns as the project files they name, in order.

    A folder gives every project file below it (a JSON file holding ``schema_version``,
    results folders and hidden folders left out), a pattern its matches (``**`` for any
    depth), sorted; a plain path is kept as given, so a missing one is reported as such.

    Raises
    ------
    ValueError
        A folder holding no project, or a pattern that matches none.
    """
    out: list[str] = []
    for item in given:
        if glob.has_magic(item):
            matches = sorted(glob.glob(item, recursive=True))
            files = [m for m in matches if os.path.isfile(m) and _is_project(m)]
            files += [f for m in matches if os.path.isdir(m) for f in _projects_below(m)]
            if not files:
                raise ValueError(f"{item!r} matches no project file; check the pattern")
            out += files
        elif os.path.isdir(item):
            files = _projects_below(item)
            if not files:
                raise ValueError(
                    f"folder {item} holds no project file (*.json with a schema_version); "
                    "make them with paperstrain project new"
                )
            out += files
        else:
            out.append(item)
    return out


@contextmanager
def _reported_frame_warnings(command: str) -> Iterator[list[str]]:
    # One line per changed frame, as for errors, instead of Python's two-line warning format.
    messages: list[str] = []
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FrameChangedWarning)
            yield messages
    finally:  # a run that fails still names the frames that changed
        _report(caught, messages, command)


def _report(caught: list, messages: list[str], command: str) -> None:
    for w in caught:
        if issubclass(w.category, FrameChangedWarning):
            messages.append(str(w.message))
            if command:
                print(f"paperstrain {command}: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def cmd_run(args: argparse.Namespace) -> int:
    """``paperstrain run PROJECT [--out DIR]``."""
    from napari_paperstrain.cli._main import print_summary  # here: cli imports this module

    outputs = output_options(args)
    # cli.run_with_progress takes no corrections, so the bar is fed by run_project.
    with (
        tqdm(desc="run", unit="frame", file=sys.stderr, disable=args.quiet, leave=False) as bar,
        _reported_frame_warnings("run"),
    ):

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        analysis = run_project(args.project, args.out, progress, outputs)
    out = Path(args.out) if args.out else results_dir(args.project)
    print_summary(analysis, out, "run")
    if args.report:
        print(f"report in {write_analysis_report(out)}")
    return 0


def run_one(project: str, out_dir: str) -> dict:
    """One batch task, run on a dask worker: the project's numbers and frame warnings.

    Bad input (ValueError, OSError) is returned as ``{"error": message}`` rather than
    raised, so that the worker does not log it as a crash with a traceback.
    """
    try:
        with _reported_frame_warnings("") as changed:
            a = run_project(project, out_dir)
    except (ValueError, OSError) as exc:
        return {"error": one_line(str(exc)) or type(exc).__name__}
    nu0 = float(a.fit.intercept)
    return {
        "frames": a.n_frames,
        "markers": int(a.valid[0].sum()),
        "nu0": nu0 if math.isfinite(nu0) else None,
        "warnings": changed,
    }


def batch_targets(projects: list[str], out_root: str | None) -> dict[Path, Path]:
    # One project reached by two paths (a symlink, ../) is run once: two runs at once
    # into one folder would remove each other's temporary files.
    paths: list[Path] = []
    files: set[str] = set()
    for p in projects:
        if (real := os.path.realpath(p)) not in files:
            files.add(real)
            paths.append(Path(p).absolute())
    targets = {
        p: Path(out_root).absolute() / results_dir(p).name if out_root else results_dir(p)
        for p in paths
    }
    seen: dict[str, Path] = {}
    for p, target in targets.items():
        t = os.path.realpath(target)  # the same folder through a link is the same folder
        if t in seen:
            raise ValueError(
                f"projects {seen[t]} and {p} would write the same results folder {target}; "
                "rename one, or drop --out-root"
            )
        seen[t] = p
    return targets


@contextmanager
def _client(address: str | None, workers: int | None) -> Iterator:
    from dask.distributed import Client, LocalCluster

    if address:
        try:
            client = Client(address)  # waits distributed.comm.timeouts.connect (30 s)
        except (OSError, ValueError) as exc:  # a refused or timed-out connection, a bad URL
            raise OSError(
                f"cannot reach the dask scheduler at {address} ({one_line(str(exc))}); check "
                "the address and that the scheduler is running"
            ) from None
        with client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=workers or DEFAULT_WORKERS,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.CRITICAL,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _submit_all(client, todo: dict[Path, Path], quiet: bool) -> Iterator[tuple[Path, dict]]:
    from dask.distributed import as_completed

    # Keys unique to this batch: on a shared scheduler, two batches submitting the same
    # key would be given each other's results.
    batch = uuid.uuid4().hex[:12]
    futures = {
        client.submit(run_one, str(p), str(t), key=f"paperstrain-{batch}-{i}", pure=False): p
        for i, (p, t) in enumerate(todo.items())
    }
    done = tqdm(
        as_completed(futures),
        total=len(futures),
        desc="batch",
        unit="project",
        file=sys.stderr,
        disable=quiet,
    )
    for future in done:
        try:
            row = future.result()
        # Any other failure (a bug, a worker killed by the OOM killer) is that project's
        # alone too: report it and go on with the others.
        except Exception as exc:
            row = {"error": f"{type(exc).__name__}: {one_line(str(exc))}"}
        row["status"] = f"FAILED: {row['error']}" if "error" in row else "ok"
        yield futures[future], row


def _table(rows: list[tuple[str, dict]]) -> str:
    head = ("project", "frames", "markers", "nu0", "status")
    body = []
    for name, r in rows:
        nu0 = r.get("nu0")
        nu0 = f"{nu0:.4f}" if isinstance(nu0, float) else "-"
        status = "; ".join([r["status"], *r.get("warnings", [])])
        body.append((name, str(r.get("frames", "-")), str(r.get("markers", "-")), nu0, status))
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(4)]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(x[:4], widths, strict=True)) + "  " + x[4]
        for x in [head, *body]
    )


def run_projects(
    projects: list[str],
    out_root: str | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    *,
    quiet: bool = True,
) -> tuple[dict[Path, Path], dict[Path, dict]]:
    """Run the projects whose results are not current, as ``batch`` does.

    Parameters
    ----------
    projects : list of str
        Project files (one reached by two paths is run once).
    out_root : str, optional
        Put each ``<project>.results`` there instead of beside its project.
    scheduler : str, optional
        An existing dask scheduler's address (default: a local cluster).
    workers : int, optional
        Worker processes of the local cluster.
    quiet : bool
        No progress bar.

    Returns
    -------
    targets : dict
        Project (absolute) to its results folder.
    rows : dict
        Project to what its run gave: ``status`` ("ok...", or "FAILED: why"), ``frames``,
        ``markers``, ``nu0`` and ``warnings``.
    """
    targets = batch_targets(expand_projects(projects), out_root)
    rows: dict[Path, dict] = {}
    todo: dict[Path, Path] = {}
    for project, target in targets.items():
        if results_current(project, target):
            done = read_done(target) or {}
            rows[project] = {**done, "status": "ok (results up to date, not rerun)"}
        else:
            todo[project] = target
    if todo:
        with _client(scheduler, workers) as client:
            rows.update(_submit_all(client, todo, quiet))
    return targets, rows


def cmd_batch(args: argparse.Namespace) -> int:
    """``paperstrain batch PROJECT... [--scheduler ADDRESS] [--workers N] [--out-root DIR]``."""
    if args.scheduler and args.workers is not None:
        raise ValueError(
            "--workers sets the size of the local cluster, but an existing scheduler "
            "(--scheduler) brings its own workers: give one of the two"
        )
    t0 = time.perf_counter()
    if args.dry_run:
        return _dry_run(batch_targets(expand_projects(args.projects), args.out_root))
    targets, rows = run_projects(
        args.projects, args.out_root, args.scheduler, args.workers, quiet=args.quiet
    )
    names = _names(targets)
    print(_table([(names[p], rows[p]) for p in targets]))
    failed = sum(r["status"].startswith("FAILED") for r in rows.values())
    for p in targets if args.report else ():
        if not rows[p]["status"].startswith("FAILED"):
            print(f"report in {write_analysis_report(targets[p])}")
    print(
        f"{len(rows) - failed} of {len(rows)} projects done, {failed} failed "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    return 1 if failed else 0


def _names(targets: dict[Path, Path]) -> dict[Path, str]:
    # Names relative to the projects' common folder: often every file is "project.json".
    common = Path(os.path.commonpath([p.parent for p in targets]))
    return {p: p.relative_to(common).as_posix() for p in targets}


def _dry_run(targets: dict[Path, Path]) -> int:
    """``batch --dry-run``: what would run and why; nothing is run or written."""
    names = _names(targets)
    rows = []
    for project, target in targets.items():
        try:
            state, why = results_status(load_project(project, check_frames=False), target)
        except ProjectError as exc:
            state, why = "fails", str(exc)
        rows.append((names[project], "skip" if state == CURRENT else "run", state, why))
    head = ("project", "action", "state", "why")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(3)]
    for r in [head, *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True)) + "  " + r[3])
    n_run = sum(r[1] == "run" for r in rows)
    print(f"{len(rows)} projects: {n_run} would run, {len(rows) - n_run} current (dry run)")
    return 0
