"""``paperstrain watch``: strain and Poisson's ratio while the test runs, from the camera's folder.

The camera (tethered shooting) writes each frame into FOLDER as it is taken; ``watch``
tracks each frame once its file is complete (:class:`~napari_paperstrain.workflow.LiveFrames`),
prints one line per frame and appends it to ``DIR/live.csv`` (flushed per line), and stops
on Ctrl-C, after ``--idle-timeout`` or, with ``--stop-at-break``, at the break. It then
writes ``analyze``'s results folder from the same run (``iter_run`` over the growing
folder): the files are those ``analyze`` gives on the folder afterwards.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import shutil
import signal
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from napari_paperstrain.cli._geometry import calibrated_lens, choose_corners
from napari_paperstrain.cli._main import (
    UsageError,
    checked_out,
    parse_roi,
    run_with_progress,
    warn_numbering_gaps,
    write_analysis,
)
from napari_paperstrain.cli._rig_flags import local_nodes, output_options, rig_options
from napari_paperstrain.engine import Parameters, Tracks, measure
from napari_paperstrain.engine.io import STDERR_LOCK, FrameSequence
from napari_paperstrain.workflow import (
    LiveFrames,
    LiveLog,
    check_rig_inputs,
    drain,
    iter_run,
    mark_results_folder,
)

__all__ = ["LIVE_COLUMNS", "add_watch_command"]

#: The columns of ``live.csv``, one row per frame as it is tracked.
LIVE_COLUMNS = (
    "frame", "file", "time_s", "mean_strain_x", "mean_strain_y", "poisson", "jaw_slip_mm",
    "valid_markers", "force_n", "lag_frames", "lag_s",
)  # fmt: skip
LIVE_FILE = "live.csv"


def add_watch_command(sub: argparse._SubParsersAction, analyze: argparse.ArgumentParser) -> None:
    """Add ``watch``: ``analyze``'s options (all of them, shared) on a folder being written."""
    w = sub.add_parser(
        "watch",
        help="follow the camera's folder during the test: a line per frame, then analyze's files",
        add_help=False,
    )
    w._add_container_actions(analyze)  # the same options as analyze, help included
    frames = next(a for a in w._actions if a.dest == "frames")
    w._remove_action(frames)
    for group in w._action_groups:
        if frames in group._group_actions:
            group._group_actions.remove(frames)
    w.add_argument("folder", metavar="FOLDER", help="the folder the camera writes the frames into")
    g = w.add_argument_group("live")
    g.add_argument(
        "--idle-timeout",
        type=_seconds,
        default=None,
        metavar="S",
        help="stop when no new frame has come for S seconds (default: only Ctrl-C)",
    )
    g.add_argument(
        "--stop-at-break",
        action="store_true",
        help="stop at the frame where the sample breaks (every marker lost)",
    )
    w.set_defaults(func=cmd_watch)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: give a number of seconds above 0")
    return value


def _say(text: str) -> None:
    with STDERR_LOCK:
        print(f"paperstrain watch: {text}", file=sys.stderr, flush=True)


class _Lines:
    """The live line of each tracked frame: stdout and ``live.csv``."""

    def __init__(self, args, frames: LiveFrames, options, path: Path) -> None:
        self.args, self.frames, self.options = args, frames, options
        self.log = None
        if options is not None and options.log_path is not None:
            self.log = LiveLog(options.log_path, options.log_columns)
        self.dt = None if options is None else options.time_shift_s
        self.interval = None if options is None else options.frame_interval_s
        self.fh = open(path, "w", newline="", encoding="utf-8")
        self.csv = csv.writer(self.fh)
        self.csv.writerow(LIVE_COLUMNS)
        self.fh.flush()
        self.behind = False
        self.broke: int | None = None

    def close(self) -> None:
        self.fh.close()

    def _time(self, i: int) -> float:
        if self.interval is not None:
            return i * self.interval
        t0, t = self.frames.capture_time(0), self.frames.capture_time(i)
        return math.nan if t0 is None or t is None else t - t0

    def __call__(self, tracks: Tracks) -> None:
        i = tracks.n_frames - 1
        pick = [0, i]
        two = Tracks(
            tracks.first, tracks.params, tracks.positions[pick], tracks.valid[pick],
            tracks.strength[pick], tracks.corrections,
        )  # fmt: skip
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")  # a Poisson fit over two frames is no fit
            a = measure(two)
        sx, sy, nu, slip = a.strain.mean_x[1], a.strain.mean_y[1], a.poisson[1], a.slip_mm[1]
        n_valid = int(tracks.valid[i].sum())
        t = self._time(i)
        force = math.nan
        if self.log is not None and self.dt is not None and math.isfinite(t):
            force = self.log.force(t, self.dt)
        lag_frames, lag_s = self.frames.lag()
        name = self.frames.paths[i].name
        self.csv.writerow(
            [i, name, _num(t), _num(sx), _num(sy), _num(nu), _num(slip), n_valid, _num(force),
             lag_frames, f"{lag_s:.3f}"]
        )  # fmt: skip
        self.fh.flush()
        text = f"{i:5d}  {name}  Sx {sx:+.6f}  Sy {sy:+.6f}  nu {nu:7.4f}  slip {slip:+.4f} mm"
        if self.log is not None:
            text += f"  force {force:.2f} N" if math.isfinite(force) else "  force -"
        if lag_frames:
            text += f"  (behind by {lag_frames} frames, {lag_s:.1f} s)"
        print(text, flush=True)
        if lag_frames >= 3 and not self.behind:
            self.behind = True
            _say(
                f"frames come faster than they are tracked: {lag_frames} frames behind "
                f"({lag_s:.1f} s); every frame is still tracked, the lines catch up"
            )
        elif self.behind and lag_frames == 0:
            self.behind = False
            _say("caught up")
        if n_valid == 0 and i > 0 and self.broke is None:
            self.broke = i
            if self.args.stop_at_break:
                _say(f"the sample broke at frame {i} ({name}): stopping")
                self.frames.stop("the sample broke")


def _num(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.9g}"


@contextlib.contextmanager
def _ctrl_c_stops(frames: LiveFrames):
    """The first Ctrl-C stops the watch (the results are still written); a second aborts."""

    def handler(signum, frame) -> None:
        if frames.stop_reason is not None:
            raise KeyboardInterrupt
        frames.stop("Ctrl-C")
        _say("stopping: the frames complete by now are tracked, then the results written "
             "(Ctrl-C again aborts)")  # fmt: skip

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: no signals to catch
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def cmd_watch(args) -> int:
    folder = Path(args.folder)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"FOLDER {folder} is a file; give the folder the camera writes into")
    for flag, given in (
        ("--results", args.results),
        ("--save-project", args.save_project),
        ("--frame-list", args.frame_list),
        ("--strain-axes", None if args.strain_axes == "grid" else args.strain_axes),
    ):
        if given is not None:
            raise UsageError(f"watch tracks the frames as they come: leave out {flag}")
    outputs = output_options(args)
    nodes = local_nodes(args)
    out = checked_out(args.out)
    options = rig_options(args)
    if options is not None:  # a bad interval or plate flag fails before the test starts
        check_rig_inputs(replace(options, log_path=None), 0)
        if options.log_path is not None and options.log_path.is_file():
            with contextlib.suppress(ValueError):  # a log just begun may hold no table yet
                check_rig_inputs(options, 0)
    roi = parse_roi(args.roi) if args.roi else None
    frames = LiveFrames(
        folder, args.raw_route, idle_timeout_s=args.idle_timeout,
        on_warning=lambda m: _say(f"warning: {m}"),
    )  # fmt: skip
    try:
        with _ctrl_c_stops(frames):
            if not args.quiet:
                _say(f"watching {folder} (Ctrl-C stops and writes the results)")
            params = Parameters(
                args.res, args.pitch_mm, args.dot_mm, args.threshold, args.base_m,
                args.min_strain_fraction, geometry=args.geometry,
                lens_distortion=args.lens_distortion,
                lens_coefficients=calibrated_lens(
                    args.lens_from, args.pitch_mm, frames.frame_shape if args.lens_from else None
                ),
                refine=args.refine,
            )  # fmt: skip
            corners, roi_record = choose_corners(roi, frames)
            out.mkdir(parents=True, exist_ok=True)
            mark_results_folder(out)  # live.csv grows there: the folder is ours from now on
            lines = _Lines(args, frames, options, out / LIVE_FILE)
            try:
                run = drain(iter_run(frames, corners, params, rig=options, on_tracked=lines))
            finally:
                lines.close()
    finally:
        frames.close()
    if not args.quiet:
        _say(f"stopped ({frames.stop_reason}) after {len(frames.paths)} frames")
    source = frames
    final = frames.final_paths
    if final != list(frames.paths):
        # A late file, or files taken by capture time against their names' order: the
        # final results are of every complete frame in file order, as analyze's.
        _say(
            "the frames were tracked in another order than their names' (a late file or "
            "capture times out of name order): the sequence is tracked again in file order"
        )
        source = FrameSequence(final, args.raw_route)
        corners, roi_record = choose_corners(roi, source)
        log = check_rig_inputs(options, len(source))
        run = run_with_progress(source, corners, params, "watch", args.quiet, rig=options, log=log)
    warn_numbering_gaps(source.paths)

    def keep_lines(tmp: Path) -> None:
        shutil.copyfile(out / LIVE_FILE, tmp / LIVE_FILE)

    write_analysis(
        args, out, run, source, nodes, roi_record, command="watch", outputs=outputs,
        extra=keep_lines,
    )  # fmt: skip
    return 0
