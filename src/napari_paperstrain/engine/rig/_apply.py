"""The test rig around the sample: reference plates, camera motion, the machine's log.

Section 2.5 of the paper: a plate with a printed chessboard on the still jaw shows the
camera's own motion, which is removed from every marker before displacements and strains
are computed (:func:`compensate_tracks`); a plate on the moving jaw shows the jaw's travel,
which synchronises the images with the testing machine's crosshead (Fig. 4b), so every frame
gets the machine's force (:func:`run_rig`). This module only chains :mod:`._plates`,
:mod:`._sync`, the machine log of :mod:`.io` and :mod:`._tensile` over tracked markers:
:func:`follow_plates`, :func:`compensate_tracks`, then, on the measured analysis,
:func:`rig_result`; :func:`run_rig` does all three for an analysis already measured.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from napari_paperstrain.engine._analysis import Analysis, Tracks
from napari_paperstrain.engine._errors import RigError, SyncError, TensileError
from napari_paperstrain.engine.io import MachineLog
from napari_paperstrain.engine.rig._plates import (
    PlateTrack,
    compensate,
    jaw_displacement_mm,
    track_plates,
)
from napari_paperstrain.engine.rig._sync import (
    SyncResult,
    find_time_shift,
    force_at,
    frame_times,
    image_times,
    machine_at,
)
from napari_paperstrain.engine.rig._tensile import (
    TensileProperties,
    log_tensile_properties,
    tensile_stress_mpa,
)

__all__ = [
    "RigResult",
    "camera_drift",
    "compensate_analysis",
    "compensate_tracks",
    "follow_plates",
    "jaw_travel_mm",
    "named_regions",
    "rig_result",
    "run_rig",
    "sequence_times",
    "with_machine_log",
]


@dataclass(frozen=True, eq=False)
class RigResult:
    """An analysis with its plates and machine data, every array one value per frame.

    Attributes
    ----------
    analysis : Analysis
        With the camera's motion removed when a fixed plate was given (else as it came).
    fixed, moving : PlateTrack or None
        The plates' corners through the sequence.
    camera : list of skimage transforms or None
        The fixed plate's motion from frame 0 to each frame: the camera's, reversed.
    jaw_mm : ndarray (F,) or None
        The moving plate's travel (mm) away from the sample's centre, camera motion removed.
    time_s : ndarray (F,) or None
        Image times from the first frame (s).
    time_source : str or None
        Whence ``time_s`` came: ``'exif'`` or ``'interval'``.
    log : MachineLog or None
        The testing machine's log, when one was given.
    sync : SyncResult or None
        None when the shift was given rather than found. When it was found but is not
        determined (:attr:`~.sync.SyncResult.determined`), there is no force, crosshead,
        stress or tensile result, and ``tensile_error`` says why.
    dt_s : float or None
        Image time + ``dt_s`` = machine time.
    force_n, crosshead_mm, stress_mpa : ndarray (F,) or None
        The log at each frame's machine time (NaN outside the log); stress needs width and
        thickness.
    width_mm, thickness_mm, clamp_length_mm : float or None
        As given, else from the log's header.
    tensile : TensileProperties or None
        ISO 1924-2 values from the log's force and crosshead at the log's rate and the
        optical ``mean_strain_y`` interpolated onto the log's times
        (:func:`~.tensile.log_tensile_properties`).
    tensile_error : str or None
        Why ``tensile`` is missing when a log was given (a one-line message).
    """

    analysis: Analysis
    fixed: PlateTrack | None = None
    moving: PlateTrack | None = None
    camera: list | None = None
    jaw_mm: np.ndarray | None = None
    time_s: np.ndarray | None = None
    time_source: str | None = None
    log: MachineLog | None = None
    sync: SyncResult | None = None
    dt_s: float | None = None
    force_n: np.ndarray | None = None
    crosshead_mm: np.ndarray | None = None
    stress_mpa: np.ndarray | None = None
    width_mm: float | None = None
    thickness_mm: float | None = None
    clamp_length_mm: float | None = None
    tensile: TensileProperties | None = None
    tensile_error: str | None = None


def compensate_tracks(tracks: Tracks, camera: Sequence) -> Tracks:
    """The tracks with the camera's motion removed: every marker in frame 0's camera.

    Parameters
    ----------
    tracks : Tracks
        Markers as tracked in the images.
    camera : sequence of transforms
        One per frame: the fixed plate's motion from frame 0 (:meth:`.PlateTrack.motions`).

    Returns
    -------
    Tracks
        Positions in frame 0's camera (:func:`.plates.compensate`); a frame whose fixed
        plate was lost has no valid marker. The tracker's flags, gaps and break are about
        the markers, not the camera: they are kept.
    """
    if len(camera) != tracks.n_frames:
        raise RigError(
            f"{len(camera)} camera motions for {tracks.n_frames} frames; "
            "track the fixed plate through the same frames as the sample"
        )
    pos = compensate(tracks.positions, list(camera))
    valid = tracks.valid & np.isfinite(pos).all(axis=-1)
    return replace(tracks, positions=pos, valid=valid)


def compensate_analysis(analysis: Analysis, camera: Sequence) -> Analysis:
    """The analysis measured again from its markers with the camera's motion removed.

    For an analysis already measured (napari applies the plates after tracking); the
    workflow removes the camera's motion from the tracks before it measures them once.

    Parameters
    ----------
    analysis : Analysis
        Markers as tracked in the images.
    camera : sequence of transforms
        One per frame: the fixed plate's motion from frame 0 (:meth:`.PlateTrack.motions`).

    Returns
    -------
    Analysis
        :func:`compensate_tracks` of its tracks, then mm, displacements, strains and
        Poisson's ratio from those.
    """
    # Measuring is above the rig in the method (the engine's layers); imported here.
    from napari_paperstrain.engine._pipeline import measure

    return measure(compensate_tracks(analysis.tracks, camera))


def camera_drift(camera: Sequence, point: ArrayLike) -> np.ndarray:
    """The camera motion per frame at ``point`` (row, col): (F, 3) dy px, dx px, rotation deg.

    The apparent shift of a still point at ``point`` (the sample's centre, say) and the
    apparent rotation of the scene; what compensation removed.

    Parameters
    ----------
    camera : sequence of transforms
        One per frame: the fixed plate's motion from frame 0 (:meth:`PlateTrack.motions`),
        skimage transforms or (3, 3) matrices.
    point : array-like of shape (2,)
        The still point (row, col) px.

    Returns
    -------
    ndarray of shape (F, 3)
        Per frame: dy px, dx px, rotation in degrees.
    """
    c = np.asarray(point, dtype=float)
    out = []
    for t in camera:
        m = np.asarray(getattr(t, "params", t), dtype=float)
        shift = m[:2, :2] @ c + m[:2, 2] - c
        out.append([shift[0], shift[1], np.degrees(np.arctan2(m[1, 0], m[0, 0]))])
    return np.array(out, dtype=float).reshape(-1, 3)


def jaw_travel_mm(
    moving: PlateTrack,
    sample_centre: ArrayLike,
    res_px_per_mm: float | None = None,
    *,
    square_mm: float | None = None,
    camera: Sequence | None = None,
) -> np.ndarray:
    """The moving jaw's travel per frame (mm), positive away from the sample's centre.

    The moving plate's displacement (:func:`.rig.jaw_displacement_mm`, camera motion
    removed when ``camera`` is given) along the frame-0 direction from ``sample_centre``
    (row, col px) to the plate: a tensile test pulls the jaw away from the sample.

    Parameters
    ----------
    moving : PlateTrack
        The moving plate's corners through the sequence.
    sample_centre : array-like of shape (2,)
        The sample's centre (row, col) px in frame 0.
    res_px_per_mm : float, optional
        The scale; else ``square_mm`` on the plate.
    square_mm : float, optional
        The plate's printed square, mm.
    camera : sequence of transforms, optional
        The fixed plate's motion per frame, removed first.

    Returns
    -------
    ndarray of shape (F,)
        The travel, mm; NaN where the plate was lost.

    Raises
    ------
    RigError
        The moving plate's centre is the sample's centre: no direction to measure along.
    """
    disp = jaw_displacement_mm(moving, res_px_per_mm, square_mm=square_mm, fixed=camera)
    direction = np.nanmean(moving.corners[0].reshape(-1, 2), axis=0) - np.asarray(sample_centre)
    norm = np.linalg.norm(direction)
    if not norm > 0:
        raise RigError("the moving plate sits on the sample's centre; mark the plate on the jaw")
    return disp @ (direction / norm)


def sequence_times(
    paths: Sequence[str | os.PathLike[str]] | None, frame_interval_s: float | None = None
) -> tuple[np.ndarray, str]:
    """Image times from the first frame (s) and their source, ``'interval'`` or ``'exif'``.

    The interval, when given, wins: it is the user's word for frames without usable times.
    EXIF times that do not increase (whole seconds, several frames a second) are refused.

    Parameters
    ----------
    paths : sequence of path-like or None
        The frame files, in order.
    frame_interval_s : float, optional
        Seconds between frames; when given, EXIF times are not read.

    Returns
    -------
    times : ndarray of shape (F,)
        Seconds from the first frame.
    source : str
        ``'interval'`` or ``'exif'``.

    Raises
    ------
    SyncError
        No files and no interval, a file without a capture time, or times that do not
        increase.
    """
    if frame_interval_s is not None:
        return frame_times(len(paths or ()), frame_interval_s), "interval"
    if not paths:
        raise SyncError("frames without files have no capture times; give the frame interval")
    t = image_times(paths)
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise SyncError(
            f"{Path(paths[i]).name} is not later than the frame before it by its EXIF time "
            "(whole seconds?); give the frame interval (--frame-interval)"
        )
    return t, "exif"


def _metadata(log: MachineLog | None, key: str, given: float | None) -> float | None:
    if given is not None or log is None:
        return given
    value = log.metadata.get(key)
    return float(value) if isinstance(value, int | float) and value > 0 else None


def named_regions(fixed_region: ArrayLike | None, moving_region: ArrayLike | None) -> dict:
    """The plate regions given, fixed first, keyed by the name their errors carry.

    Parameters
    ----------
    fixed_region, moving_region : array-like or None
        The plates' regions in frame 0 (a box or four vertices), None when not given.

    Returns
    -------
    dict
        ``"fixed plate"`` and ``"moving plate"`` to their regions, those given, in that
        order.
    """
    pairs = (("fixed plate", fixed_region), ("moving plate", moving_region))
    return {name: region for name, region in pairs if region is not None}


def run_rig(
    frames: Sequence[np.ndarray],
    analysis: Analysis,
    *,
    fixed_region: ArrayLike | None = None,
    moving_region: ArrayLike | None = None,
    pattern: tuple[int, int] | None = None,
    motion: str = "rigid",
    square_mm: float | None = None,
    times: np.ndarray | None = None,
    time_source: str | None = None,
    log: MachineLog | None = None,
    time_shift_s: float | None = None,
    width_mm: float | None = None,
    thickness_mm: float | None = None,
    clamp_length_mm: float | None = None,
    tracks: Sequence[PlateTrack] | None = None,
) -> RigResult:
    """Plates, compensation, synchronisation and force for an analysed sequence.

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        The frames the analysis was made from (read once more for the plates, unless
        ``tracks`` are given).
    analysis : Analysis
        The markers as tracked in the images.
    fixed_region, moving_region : array-like, optional
        Each plate's region in frame 0 (:func:`.rig.find_chessboard_corners`).
    pattern : (int, int), optional
        The plates' inner corners (n_rows, n_cols); the largest board found when omitted.
    motion : {'rigid', 'similarity', 'affine'}
        The camera motion removed. Rigid (turn and shift) by default: a plate's scale is
        known only to about its corners' error over its size, and that error would pass
        one for one into the strains; choose similarity when the camera may move along
        its axis.
    square_mm : float, optional
        The plates' printed square (mm), scaling the jaw travel on the plate itself;
        default the sample's RES.
    times : ndarray (F,), optional
        Image times (s; :func:`sequence_times`); needed with ``log``.
    time_source : str, optional
        Where ``times`` came from (exif, interval), kept in the result's ``time_source``.
    log : MachineLog, optional
        The testing machine's log (:func:`~.io.read_machine_log`): with it the
        forces, stress and ISO 1924-2 properties are added (:func:`with_machine_log`).
    time_shift_s : float, optional
        Image time + shift = machine time, when known; else found from the moving plate.
    width_mm, thickness_mm, clamp_length_mm : float, optional
        The specimen; default the log's header values.
    tracks : sequence of PlateTrack, optional
        The plates already followed while the sequence was analysed
        (:class:`~.rig.PlateTracker` fed by :func:`iter_analyze`), one per
        region given, fixed first; else the frames are read once more to follow them.

    Returns
    -------
    RigResult
    """
    fixed, moving = follow_plates(
        frames, fixed_region=fixed_region, moving_region=moving_region, pattern=pattern,
        tracks=tracks,
    )  # fmt: skip
    camera = None if fixed is None else fixed.motions(motion)
    if camera is not None:
        analysis = compensate_analysis(analysis, camera)
    return rig_result(
        analysis,
        fixed,
        moving,
        camera=camera,
        square_mm=square_mm,
        times=times,
        time_source=time_source,
        log=log,
        time_shift_s=time_shift_s,
        width_mm=width_mm,
        thickness_mm=thickness_mm,
        clamp_length_mm=clamp_length_mm,
    )


def follow_plates(
    frames: Sequence[np.ndarray],
    *,
    fixed_region: ArrayLike | None = None,
    moving_region: ArrayLike | None = None,
    pattern: tuple[int, int] | None = None,
    tracks: Sequence[PlateTrack] | None = None,
) -> tuple[PlateTrack | None, PlateTrack | None]:
    """The fixed and the moving plate through the sequence (None where no region is given).

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        The frames, read to follow the plates unless ``tracks`` are given.
    fixed_region, moving_region : array-like, optional
        Each plate's region in frame 0, where
        :func:`~napari_paperstrain.engine.detect.find_chessboard_corners` looks for it.
    pattern : (int, int), optional
        The plates' inner corners (n_rows, n_cols); the largest board found when omitted.
    tracks : sequence of PlateTrack, optional
        The plates already followed while the sequence was tracked
        (:class:`~.plates.PlateTracker`), one per region given, fixed first.

    Returns
    -------
    fixed, moving : PlateTrack or None
    """
    regions = named_regions(fixed_region, moving_region)
    if tracks is None:
        names = list(regions)
        tracks = track_plates(frames, list(regions.values()), pattern, names) if names else ()
    elif len(tracks) != len(regions):
        raise RigError(f"{len(tracks)} plate tracks given for {len(regions)} plate regions")
    found = iter(tracks)
    fixed = next(found) if fixed_region is not None else None
    moving = next(found) if moving_region is not None else None
    return fixed, moving


def rig_result(
    analysis: Analysis,
    fixed: PlateTrack | None,
    moving: PlateTrack | None,
    *,
    camera: Sequence | None = None,
    square_mm: float | None = None,
    times: np.ndarray | None = None,
    time_source: str | None = None,
    log: MachineLog | None = None,
    time_shift_s: float | None = None,
    width_mm: float | None = None,
    thickness_mm: float | None = None,
    clamp_length_mm: float | None = None,
) -> RigResult:
    """The rig's result for an analysis measured with the camera's motion removed.

    Parameters
    ----------
    analysis : Analysis
        Measured from :func:`compensate_tracks` of the tracks when there is a fixed plate.
    fixed, moving : PlateTrack or None
        :func:`follow_plates`'.
    camera : sequence of transforms, optional
        The fixed plate's motions (:meth:`.PlateTrack.motions`) removed from ``analysis``.
    square_mm, times, time_source, log, time_shift_s, width_mm, thickness_mm, clamp_length_mm
        As :func:`run_rig`.

    Returns
    -------
    RigResult
    """
    jaw = None
    if moving is not None:
        centre = np.nanmean(analysis.first.corners, axis=0)
        res = None if square_mm is not None else analysis.scale_px_per_mm
        jaw = jaw_travel_mm(moving, centre, res, square_mm=square_mm, camera=camera)
    rig = RigResult(analysis, fixed, moving, camera=camera, jaw_mm=jaw, time_s=times,
                    time_source=time_source)  # fmt: skip
    if log is None:
        return rig
    return with_machine_log(
        rig,
        log,
        time_shift_s=time_shift_s,
        width_mm=width_mm,
        thickness_mm=thickness_mm,
        clamp_length_mm=clamp_length_mm,
    )


def with_machine_log(
    rig: RigResult,
    log: MachineLog,
    *,
    time_shift_s: float | None = None,
    width_mm: float | None = None,
    thickness_mm: float | None = None,
    clamp_length_mm: float | None = None,
) -> RigResult:
    """The machine log synchronised with a rig's images: shift, force per frame, ISO 1924-2.

    The last step of :func:`run_rig`, on its own so that results read back from disk
    (image times and jaw travel from ``strain.csv``) give the very same sync and forces.

    Parameters
    ----------
    rig : RigResult
        With ``time_s`` (one per frame) and, unless ``time_shift_s`` is given, ``jaw_mm``.
    log : MachineLog
        The testing machine's log (:func:`~.io.read_machine_log`).
    time_shift_s : float, optional
        Image time + shift = machine time, when known; else found from ``rig.jaw_mm``.
    width_mm, thickness_mm, clamp_length_mm : float, optional
        The specimen; default the log's header values.

    Returns
    -------
    RigResult
        ``rig`` with the log, sync, forces, stress and tensile properties.
    """
    analysis, times, jaw = rig.analysis, rig.time_s, rig.jaw_mm
    if times is None or len(times) != analysis.n_frames:
        raise RigError("a machine log needs one image time per frame; give the frame interval")
    sync = None
    if time_shift_s is not None:
        dt = float(time_shift_s)
    elif jaw is not None:
        # The scale is fitted: the crosshead includes the load frame's compliance and the
        # plate need not be in the sample's plane, and a scale error would bias the shift.
        sync = find_time_shift(times, jaw, log.time_s, log.crosshead_mm, fit_scale=True)
        dt = sync.dt
        if not sync.determined:
            # A shift the motion cannot fix gives forces of another moment of the test.
            why = f"the time shift is not determined: {sync.problem}; give --time-shift"
            return replace(rig, log=log, sync=sync, dt_s=dt, tensile_error=why)
    else:
        raise RigError(
            "a machine log needs the moving plate (to find the time shift) or the shift itself"
        )
    force = force_at(times, dt, log)
    cross = machine_at(times, dt, log.time_s, log.crosshead_mm)
    width = _metadata(log, "width_mm", width_mm)
    thickness = _metadata(log, "thickness_mm", thickness_mm)
    clamp = _metadata(log, "clamp_length_mm", clamp_length_mm)
    stress = tensile_stress_mpa(force, width, thickness) if width and thickness else None
    tensile, why = None, None
    if width is None:
        why = "no specimen width (give --width-mm, or a log whose header has it)"
    else:
        try:
            # On the log's samples: the frames' times would miss the force between them.
            tensile = log_tensile_properties(
                times, analysis.strain.mean_y, dt, log.time_s, log.force_n, width,
                thickness, clamp, crosshead_mm=log.crosshead_mm,
            )  # fmt: skip
        except TensileError as exc:
            why = str(exc)
    return replace(
        rig,
        log=log,
        sync=sync,
        dt_s=dt,
        force_n=force,
        crosshead_mm=cross,
        stress_mpa=stress,
        width_mm=width,
        thickness_mm=thickness,
        clamp_length_mm=clamp,
        tensile=tensile,
        tensile_error=why,
    )
