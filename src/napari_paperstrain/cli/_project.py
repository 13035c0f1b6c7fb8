"""``paperstrain run`` and ``paperstrain batch``: saved projects, rerun headless.

``batch`` runs each project as one dask.distributed task (a LocalCluster of processes by
default, or an existing scheduler), so frames are read on the worker and only a few numbers
come back. It is resumable: a project whose results folder holds a ``done.json`` matching
the project as it is now is skipped, and results are written as a whole
(:func:`~napari_paperstrain.project._store.run_project`), so a batch killed at any moment and
started again redoes only the unfinished projects.
"""

from __future__ import annotations

import argparse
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

from napari_paperstrain.project import (
    FrameChangedWarning,
    results_current,
    results_dir,
    run_project,
)
from napari_paperstrain.workflow import one_line, read_done

__all__ = ["DEFAULT_WORKERS", "add_project_commands", "run_one"]

#: Worker processes of the local cluster: one per core of a small lab PC.
DEFAULT_WORKERS = 2


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, not {value}")
    return value


def add_project_commands(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` and ``batch`` subcommands to the ``paperstrain`` parser."""
    r = sub.add_parser("run", help="rerun a saved project headless and write its results")
    r.add_argument("project", help="a project file saved from napari")
    r.add_argument(
        "--out", default=None, metavar="DIR", help="results folder (<project>.results beside it)"
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    b = sub.add_parser("batch", help="run many projects in parallel (dask), resumably")
    b.add_argument("projects", nargs="+", metavar="PROJECT", help="project files")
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
    b.set_defaults(func=cmd_batch)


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

    # cli._run_with_progress takes no corrections, so the bar is fed by run_project.
    with (
        tqdm(desc="run", unit="frame", file=sys.stderr, disable=args.quiet, leave=False) as bar,
        _reported_frame_warnings("run"),
    ):

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        analysis = run_project(args.project, args.out, progress)
    print_summary(analysis, Path(args.out) if args.out else results_dir(args.project), "run")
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


def cmd_batch(args: argparse.Namespace) -> int:
    """``paperstrain batch PROJECT... [--scheduler ADDRESS] [--workers N] [--out-root DIR]``."""
    if args.scheduler and args.workers is not None:
        raise ValueError(
            "--workers sets the size of the local cluster, but an existing scheduler "
            "(--scheduler) brings its own workers: give one of the two"
        )
    t0 = time.perf_counter()
    targets = batch_targets(args.projects, args.out_root)
    rows: dict[Path, dict] = {}
    todo: dict[Path, Path] = {}
    for project, target in targets.items():
        if results_current(project, target):
            done = read_done(target) or {}
            rows[project] = {**done, "status": "ok (results up to date, not rerun)"}
        else:
            todo[project] = target
    if todo:
        with _client(args.scheduler, args.workers) as client:
            rows.update(_submit_all(client, todo, args.quiet))
    # Names relative to the projects' common folder: often every file is "project.json".
    common = Path(os.path.commonpath([p.parent for p in targets]))
    print(_table([(p.relative_to(common).as_posix(), rows[p]) for p in targets]))
    failed = sum(r["status"].startswith("FAILED") for r in rows.values())
    print(
        f"{len(rows) - failed} of {len(rows)} projects done, {failed} failed "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    return 1 if failed else 0
