"""The reference plates and the testing machine of one analysis, and applying them.

Shared by ``paperstrain analyze`` (its flags), ``paperstrain run`` and ``batch`` (a
project's rig section) and napari's plates step (its controls): one :class:`RigOptions`
and one :func:`apply_rig` for all three.

The flags (:mod:`._machine_flags`) are optional; :func:`apply_machine` runs after the
sample's tracking and before any result is written (the camera's motion must be removed
before displacements and strains are computed), and :func:`write_machine_results` adds
its files once the standard ones are written. Without these flags ``analyze`` is unchanged.

Added to ``strain.csv`` (after the standard columns, only with the flags that give them):
``camera_dy_px``, ``camera_dx_px``, ``camera_rotation_deg`` (fixed plate: the camera motion
removed, at the sample's centre), ``jaw_mm`` (moving plate: its travel away from the sample),
``time_s`` (image time from the first frame), ``machine_time_s``, ``force_n``,
``crosshead_mm`` and ``stress_mpa`` (machine log). With a fixed plate the marker positions of
``markers.csv`` are in the first frame's camera. New files: ``plates.npz`` (corners per
frame), ``sync.json``, ``tensile.json``, ``sync.png``, ``force_strain.png`` and, with a log,
``local_strain_force.csv`` (the local strains of the ``--local-node`` nodes per frame, with
the force: :data:`~._machine_results.LOCAL_COLUMNS`).

The flags become a :class:`RigOptions` (:func:`~._machine_flags.rig_options`), which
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

from napari_paperstrain.engine import Analysis
from napari_paperstrain.engine.io import MachineLog, read_machine_log
from napari_paperstrain.engine.rig import (
    PlateTracker,
    RigResult,
    named_regions,
    run_rig,
    sequence_times,
)
from napari_paperstrain.workflow._rig_results import write_machine_results

__all__ = [
    "MachineOptionError",
    "RigOptions",
    "apply_machine",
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


def apply_rig(
    frames: Sequence[np.ndarray],
    analysis: Analysis,
    options: RigOptions,
    paths: Sequence[str | os.PathLike[str]] | None = None,
    plates: PlateTracker | None = None,
    log: MachineLog | None = None,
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
    log : MachineLog, optional
        ``options``' machine log as :func:`check_rig_inputs` read it (read here if None).

    Returns
    -------
    analysis : Analysis
        Camera motion removed when a fixed plate is given.
    rig : RigResult
    """
    if log is None and options.log_path is not None:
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
    return read_machine_log(options.log_path, columns=options.log_columns)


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
    options: RigOptions | None,
    frames,
    analysis: Analysis,
    plates: PlateTracker | None = None,
    log: MachineLog | None = None,
) -> tuple[Analysis, RigResult | None]:
    """Plates, compensation and machine log for ``analyze``, as its flags ask.

    ``options``: :func:`rig_options` of the flags. Returns the analysis to write (camera
    motion removed with ``--fixed-plate``) and the rig's result, or the analysis unchanged
    and None when no plate or log flag is given. ``plates``: :func:`plate_tracker`'s, when
    it followed the plates during the analysis; ``log``: :func:`check_rig_inputs`'.
    """
    if options is None:
        return analysis, None
    return apply_rig(frames, analysis, options, getattr(frames, "paths", None), plates, log)
