"""What tracking saw, in the result files: the ``flags`` column and the summary's events.

:func:`marker_flags` gives the markers.csv / fields.npz ``flags``, :func:`tracking_summary`
the summary.json keys ``break_frame``, ``last_valid_frame``, ``gaps`` and
``reregistered_frames``, both from the tracker's :class:`~.track.TrackReport` when the
analysis carries one. :func:`read_tracking` rebuilds that report from the files, so that
results read back from disk (:func:`napari_paperstrain.project.load_results`) write the
very same files again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from napari_paperstrain.engine._analysis import Analysis
from napari_paperstrain.engine.detect import template_support
from napari_paperstrain.engine.strain import ANGLE_WARNING_DEG, fit_warning, grid_load_angle
from napari_paperstrain.engine.track import MarkerFlag, TrackReport, first_break, suspect_unplaced

__all__ = [
    "analysis_warnings",
    "break_frame",
    "crowded_dots_warning",
    "empty_frames_warning",
    "grid_angle_warning",
    "marker_flags",
    "read_tracking",
    "suspect_dots_warning",
    "suspect_first_dots",
    "tracking_summary",
]


def break_frame(a: Analysis) -> int | None:
    """The frame at which the sample broke, or None if it did not.

    From the tracker's report when the analysis carries one, else found afresh from the
    tracked positions (:func:`~.track.first_break`).

    Parameters
    ----------
    a : Analysis
        The analysis.

    Returns
    -------
    int or None
        The first frame of the break (every marker invalid from it on), None without one.
    """
    report = getattr(a, "tracking", None)
    if report is not None:
        return report.break_frame
    return first_break(a.positions, a.valid, a.first.pitch_px)


# The bits that make a marker invalid: every invalid marker carries at least one of them.
_INVALIDATING = (
    MarkerFlag.NOT_FOUND
    | MarkerFlag.WEAK
    | MarkerFlag.ASYMMETRIC
    | MarkerFlag.INCONSISTENT
    | MarkerFlag.BROKEN
)


def _report(a: Analysis) -> TrackReport | None:
    report = getattr(a, "tracking", None)
    if report is None or report.flags.shape != a.valid.shape:
        return None
    return report


def _flags_from_tracks(a: Analysis) -> np.ndarray:
    """The flags that the tracked positions alone show, for an analysis without a report.

    Such an analysis was recomputed after tracking (camera motion removed by a fixed
    plate, :func:`~.rig.compensate_analysis`): a marker valid again after invalid frames
    is ``RECOVERED``, the frames from the break on are ``BROKEN``.
    """
    valid = a.valid
    flags = np.zeros(valid.shape, np.uint8)
    back = np.zeros(valid.shape, bool)
    back[1:] = valid[1:] & ~valid[:-1] & valid[0]
    flags[back] |= np.uint8(MarkerFlag.RECOVERED)
    broke = break_frame(a)
    if broke is not None:
        flags[broke:] |= np.uint8(MarkerFlag.BROKEN)
    return flags


def marker_flags(a: Analysis) -> np.ndarray:
    """The ``flags`` column: :class:`~.track.MarkerFlag` bits per marker per frame.

    The tracker's flags (:attr:`.Analysis.tracking`), or those the tracked positions show
    when the analysis has no report. An invalid marker for which tracking gave no reason
    (a node without a dot, or deleted, in the first frame; a marker removed after
    tracking) is ``NOT_FOUND``, so that ``flags`` is 0 exactly for clean valid markers.

    Parameters
    ----------
    a : Analysis
        The analysis.

    Returns
    -------
    ndarray of shape (F, R, C), uint8
    """
    report = _report(a)
    flags = report.flags.astype(np.uint8) if report is not None else _flags_from_tracks(a)
    unexplained = ~a.valid & (flags & np.uint8(_INVALIDATING) == 0)
    flags[unexplained] |= np.uint8(MarkerFlag.NOT_FOUND)
    return flags


def _gaps_from_tracks(valid: np.ndarray, broke: int | None) -> list:
    """(row, col, first lost, recovered or None) of every run of invalid frames before
    the break, for the markers valid in the first frame."""
    end = valid.shape[0] if broke is None else broke
    gaps = []
    for r, c in zip(*np.nonzero(valid[0]), strict=True):
        lost = np.flatnonzero(~valid[:end, r, c])
        if not len(lost):
            continue
        # Split the lost frames into runs of consecutive frames.
        runs = np.split(lost, np.flatnonzero(np.diff(lost) > 1) + 1)
        for run in runs:
            after = int(run[-1]) + 1
            gaps.append((int(r), int(c), int(run[0]), after if after < end else None))
    return gaps


def tracking_summary(a: Analysis) -> dict:
    """``break_frame`` (None: no break), ``last_valid_frame``, ``gaps`` and
    ``reregistered_frames``.

    From the tracker's report (:func:`read_tracking` gives it back for results read from
    disk, so they write the same summary), or from the tracked positions without one.

    Parameters
    ----------
    a : Analysis
        The analysis.

    Returns
    -------
    dict
        ``break_frame`` (int or None), ``last_valid_frame`` (int), ``gaps`` (a list of
        ``{"grid_row", "grid_col", "first_lost_frame", "recovered_frame"}``, the last None
        when the marker never came back) and ``reregistered_frames`` (a list of
        ``{"frame", "shift_px"}``, the grid's shift (rows, cols)).
    """
    broke = break_frame(a)
    report = _report(a)
    if report is not None:
        gaps, moved = report.gaps, report.reregistered
    else:
        gaps, moved = _gaps_from_tracks(a.valid, broke), []
    return {
        "break_frame": broke,
        "last_valid_frame": a.n_frames - 1 if broke is None else broke - 1,
        "gaps": [
            {
                "grid_row": int(r),
                "grid_col": int(c),
                "first_lost_frame": int(lost),
                "recovered_frame": None if back is None else int(back),
            }
            for r, c, lost, back in gaps
        ],
        "reregistered_frames": [
            {"frame": int(f), "shift_px": [float(shift[0]), float(shift[1])]} for f, shift in moved
        ],
    }


def read_tracking(folder: str | Path, shape: tuple[int, ...]) -> TrackReport | None:
    """The tracking report held in a results folder written by :func:`write_results`.

    Parameters
    ----------
    folder : str or Path
        The results folder (its ``summary.json`` and ``fields.npz``).
    shape : tuple of int
        (frames, grid rows, grid cols) of the analysis read back.

    Returns
    -------
    TrackReport or None
        None for results written before ``flags`` were stored.

    Raises
    ------
    ValueError
        The files hold flags or tracking events that do not fit ``shape``.
    """
    folder = Path(folder)
    with np.load(folder / "fields.npz") as fields:
        if "flags" not in fields.files:
            return None
        flags = np.asarray(fields["flags"], np.uint8)
    if flags.shape != tuple(shape):
        raise ValueError(f"fields.npz holds flags of shape {flags.shape}, not {tuple(shape)}")
    try:
        info = json.loads((folder / "summary.json").read_text())
        gaps = [
            (
                int(g["grid_row"]),
                int(g["grid_col"]),
                int(g["first_lost_frame"]),
                None if g["recovered_frame"] is None else int(g["recovered_frame"]),
            )
            for g in info["gaps"]
        ]
        moved = [
            (int(m["frame"]), (float(m["shift_px"][0]), float(m["shift_px"][1])))
            for m in info["reregistered_frames"]
        ]
        broke = info["break_frame"]
        broke = None if broke is None else int(broke)
    except (KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"summary.json has no readable tracking events ({exc!r})") from None
    return TrackReport(flags, moved, gaps, broke)


def empty_frames_warning(analysis: Analysis) -> str | None:
    """ "no marker was tracked in frames ..." when whole frames lost every marker, or None.

    Parameters
    ----------
    analysis : Analysis
        The analysis, as :func:`analyze` returns it or as read back from a results folder.

    Returns
    -------
    str or None
        The warning naming those frames (the first 8), or None. Frames after a break are
        not counted: no frame has markers there.
    """
    empty = np.flatnonzero(~analysis.valid.any(axis=(1, 2)))
    broke = analysis.tracking.break_frame if analysis.tracking is not None else None
    if broke is not None:
        empty = empty[empty < broke]  # after the break no frame has markers, by design
    if not len(empty):
        return None
    shown = ", ".join(map(str, empty[:8])) + (", ..." if len(empty) > 8 else "")
    frames, their = ("frame", "its") if len(empty) == 1 else ("frames", "their")
    return (
        f"no marker was tracked in {frames} {shown} of {analysis.n_frames}: {their} strains "
        "are empty; check those frames (focus, light, a jump) or the threshold"
    )


def suspect_first_dots(analysis: Analysis) -> list[tuple[int, int]]:
    """(grid_row, grid_col) of the first frame's dots a fibre probably crosses.

    :func:`~.track.suspect_unplaced` of the first frame and the corrections (napari
    rings the same dots).

    Parameters
    ----------
    analysis : Analysis
        The analysis, as :func:`analyze` returns it or as read back from a results folder.

    Returns
    -------
    list of (int, int)
        (grid_row, grid_col) of each suspect dot, row by row; nodes placed by hand are not
        named.
    """
    first = analysis.first
    placed = [(r, c) for r, c, _, _ in analysis.corrections.forced]
    suspect = suspect_unplaced(first.asymmetry, first.assignment.valid, placed)
    return [(int(r), int(c)) for r, c in np.argwhere(suspect)]


def suspect_dots_warning(analysis: Analysis) -> str | None:
    """ "n dots of frame 0 look crossed by a fibre ..." naming them, or None.

    Parameters
    ----------
    analysis : Analysis
        The analysis, as :func:`analyze` returns it or as read back from a results folder.

    Returns
    -------
    str or None
        The warning naming the nodes (the first 8) of :func:`suspect_first_dots`, or None.
    """
    nodes = suspect_first_dots(analysis)
    if not nodes:
        return None
    shown = ", ".join(f"({r}, {c})" for r, c in nodes[:8]) + (", ..." if len(nodes) > 8 else "")
    dots, look = ("1 dot", "looks") if len(nodes) == 1 else (f"{len(nodes)} dots", "look")
    return (
        f"{dots} of frame 0 {look} crossed by a fibre or a speck (grid_row, grid_col: "
        f"{shown}; summary.json suspect_dots): their centres may be off by up to a pixel "
        "and their local strains wrong, though tracking cannot flag them; look at them "
        "(napari: Edit grid shows them ringed) and delete those on a fibre"
    )


def crowded_dots_warning(analysis: Analysis) -> str | None:
    """A warning when the dots are too close for the sub-pixel template's full reach.

    Parameters
    ----------
    analysis : Analysis
        The analysis, as :func:`analyze` returns it or as read back from a results folder.

    Returns
    -------
    str or None
        The warning, naming the dot size, the pitch and the template's reach; None when
        the template reaches as far as on a roomier grid.
    """
    first = analysis.first
    radius = 0.5 * first.dot_mm * first.res_px_per_mm
    used, wanted = template_support(radius, first.pitch_px)
    if used >= wanted:
        return None
    return (
        f"the dots are crowded: {2 * radius:.1f} px dots {first.pitch_px:.1f} px apart leave "
        f"the sub-pixel template {used:.1f} of the {wanted:.1f} px it reaches on a roomier "
        "grid; with blurred optics the centres can be off by 0.02 to 0.08 px (docs/method.md: "
        "where a hundredth of a pixel holds): photograph closer, or print smaller dots"
    )


def grid_angle_warning(a: Analysis) -> str | None:
    """The warning for a grid at over :data:`~.strain.ANGLE_WARNING_DEG` to the load.

    Parameters
    ----------
    a : Analysis
        Its mean strain tensor gives the principal stretch, the load's direction.

    Returns
    -------
    str or None
        One line, or None when the grid lies along the load (or no frame strains enough
        to tell).
    """
    angle = grid_load_angle(a.strain)
    if angle is None or abs(angle.angle_deg) <= ANGLE_WARNING_DEG:
        return None
    return (
        f"the grid lies at {abs(angle.angle_deg):.1f} deg to the principal stretch (the "
        f"load, from the mean strain tensor at frame {angle.frame}): the strains of the "
        "grid's lines (Sx, Sy, nu) are not along the load; align the grid with the load, "
        "or give --strain-axes load for the mean strains on the load's axes "
        "(summary.json grid_load_angle_deg)"
    )


def analysis_warnings(analysis: Analysis) -> list[str]:
    """The one-line warnings an analysis deserves: frames without markers, a thin fit,
    first-frame dots a fibre crosses, dots too crowded for the sub-pixel template, a
    grid at an angle to the load.

    Parameters
    ----------
    analysis : Analysis
        The analysis, as :func:`analyze` returns it or as read back from a results folder.

    Returns
    -------
    list of str
        One line per warning, in that order; empty when none applies.
    """
    a = analysis
    notes = (
        empty_frames_warning(a),
        fit_warning(a.strain.mean_y, a.fit, a.params.min_strain_fraction),
        suspect_dots_warning(a),
        crowded_dots_warning(a),
        grid_angle_warning(a),
    )
    return [note for note in notes if note is not None]
