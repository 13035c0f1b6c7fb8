"""The reference plates and the testing machine of one analysis, and applying them.

Shared by ``paperstrain analyze`` (its flags), ``paperstrain run`` and ``batch`` (a
project's rig section) and napari's plates step (its controls): one :class:`RigOptions`
and one :func:`apply_rig` for all three.

The flags (``paperstrain analyze``'s, :mod:`napari_paperstrain.cli`) are optional;
:func:`apply_rig` runs after the sample's tracking and before it is measured (the
camera's motion must be removed before displacements and strains are computed), and
:func:`write_machine_results` adds its files once the standard ones are written. Without
these flags ``analyze`` gives the standard files alone.

Added to ``strain.csv`` (after the standard columns, only with the flags that give them):
``camera_dy_px``, ``camera_dx_px``, ``camera_rotation_deg`` (fixed plate: the camera motion
removed, at the sample's centre), ``jaw_mm`` (moving plate: its travel away from the sample),
``time_s`` (image time from the first frame), ``machine_time_s``, ``force_n``,
``crosshead_mm`` and ``stress_mpa`` (machine log). With a fixed plate the marker positions of
``markers.csv`` are in the first frame's camera. New files: ``plates.npz`` (corners per
frame), ``sync.json``, ``tensile.json``, ``sync.png``, ``force_strain.png`` and, with a log,
``local_strain_force.csv`` (the local strains of the ``--local-node`` nodes per frame, with
the force: :data:`~napari_paperstrain.workflow.LOCAL_COLUMNS`).

The flags become a :class:`RigOptions` (the command line's ``rig_options``), which
:func:`apply_rig` runs:
``paperstrain run`` and napari's plates step build the same options from a project or from
their controls, so all three give the same results from the same settings.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from napari_paperstrain.engine import Analysis, Tracks, measure
from napari_paperstrain.engine.io import MachineLog, read_machine_log
from napari_paperstrain.engine.rig import (
    PlateTracker,
    RigResult,
    compensate_tracks,
    follow_plates,
    named_regions,
    rig_result,
    sequence_times,
)
from napari_paperstrain.workflow._rig_results import write_machine_results

__all__ = [
    "MachineOptionError",
    "RigOptions",
    "apply_rig",
    "plate_tracker",
    "write_machine_results",
]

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
    log_segment : {None, 'first', 'last'}
        ``--log-segment``: the run of the log kept where its time runs backwards (None:
        such a log is refused).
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
    log_segment: Literal["first", "last"] | None = None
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


def apply_rig(
    frames: Sequence[np.ndarray],
    tracks: Tracks,
    options: RigOptions,
    paths: Sequence[str | os.PathLike[str]] | None = None,
    plates: PlateTracker | None = None,
    log: MachineLog | None = None,
) -> tuple[Analysis, RigResult]:
    """Plates, compensation and machine log as ``options`` ask, then the tracks measured once.

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        The frames ``tracks`` were tracked in (read once more for the plates, unless
        ``plates`` followed them during the tracking).
    tracks : Tracks
        The markers as tracked, with no camera motion removed yet (an analysis's
        :attr:`~napari_paperstrain.engine.Analysis.tracks` when it was measured already).
    options : RigOptions
    paths : sequence of path-like, optional
        The frame files, for their EXIF capture times (not needed with a frame interval).
    plates : PlateTracker, optional
        :func:`plate_tracker`'s, fed every frame by the tracking.
    log : MachineLog, optional
        ``options``' machine log as :func:`check_rig_inputs` read it (read here if None).

    Returns
    -------
    analysis : Analysis
        Measured with the camera's motion removed when a fixed plate is given.
    rig : RigResult
    """
    if log is None and options.log_path is not None:
        log = read_machine_log(
            options.log_path, columns=options.log_columns, segment=options.log_segment
        )
    times = source = None
    if log is not None or options.frame_interval_s is not None:
        if options.frame_interval_s is not None:
            paths = paths or [""] * tracks.n_frames  # only their number counts
        times, source = sequence_times(paths, options.frame_interval_s)
    fixed, moving = follow_plates(
        frames,
        fixed_region=options.fixed_region,
        moving_region=options.moving_region,
        pattern=options.pattern,
        tracks=None if plates is None else plates.tracks(),
    )
    camera = None if fixed is None else fixed.motions(options.motion)
    if camera is not None:
        tracks = compensate_tracks(tracks, camera)
    rig = rig_result(
        measure(tracks),
        fixed,
        moving,
        camera=camera,
        square_mm=options.square_mm,
        times=times,
        time_source=source,
        log=log,
        **options.sync_settings(),
    )
    return rig.analysis, rig


def check_rig_inputs(options: RigOptions | None, n_frames: int) -> MachineLog | None:
    """Read the machine log and check the frame interval before the tracking.

    So that a missing log, a bad column or a bad interval fails in seconds rather than
    after the whole sequence was tracked. Returns the log (None without one), for
    :func:`apply_rig`. EXIF capture times are left to :func:`apply_rig`: reading them
    means opening every frame.
    """
    if options is None or not options.applies():
        return None
    if options.frame_interval_s is not None:
        sequence_times([""] * n_frames, options.frame_interval_s)
    if options.log_path is None:
        return None
    return read_machine_log(
        options.log_path, columns=options.log_columns, segment=options.log_segment
    )


def plate_tracker(options: RigOptions | None, n_frames: int | None) -> PlateTracker | None:
    """The plates of ``options`` to follow while the sequence is analysed, or None.

    ``n_frames`` None: a sequence that grows while it is analysed.

    Pass its ``step`` as ``iter_track``'s ``on_frame`` and the tracker to
    :func:`apply_rig`: the plates then cost no second read of the frames.
    """
    if options is None or not options.applies():
        return None
    regions = named_regions(options.fixed_region, options.moving_region)
    if not regions:
        return None
    return PlateTracker(list(regions.values()), options.pattern, n_frames, list(regions))
