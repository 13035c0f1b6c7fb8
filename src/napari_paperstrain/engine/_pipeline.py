"""The method chained over a sequence: first frame, tracking, analysis.

:func:`setup_first_frame` (steps 2-4 on frame 0), :func:`iter_track` (step 5 on every
later frame) and :func:`measure` (steps 6-7); :func:`iter_analyze` chains them. The
generators yield progress so that callers own its display: the CLI drives a text
progress bar with them, the napari plugin a ``thread_worker``.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence
from dataclasses import replace

import numpy as np

from napari_paperstrain.engine._analysis import Analysis, FirstFrame, Tracks
from napari_paperstrain.engine._params import Parameters
from napari_paperstrain.engine.detect import (
    check_corners_inside,
    check_forced_inside,
    detect_dots,
    estimate_dot_diameter,
    refine_subpixel,
    resolution_from_roi,
    roi_mask,
)
from napari_paperstrain.engine.geometry import (
    assign_projective,
    fit_mapping,
    plane_strains,
)
from napari_paperstrain.engine.grid import (
    Corrections,
    assign_grid,
    order_corners,
    snap_corners,
)
from napari_paperstrain.engine.io import prefetch
from napari_paperstrain.engine.strain import (
    StrainResult,
    fit_poisson,
    jaw_slip,
    mean_strain_noise,
    poisson_ratio,
    scale_from_grid,
    strain_profiles,
)
from napari_paperstrain.engine.track import Tracker, TrackReport, dot_asymmetry

__all__ = ["analyze", "iter_analyze", "iter_track", "measure", "setup_first_frame"]


def setup_first_frame(
    image: np.ndarray,
    corners: np.ndarray,
    params: Parameters = Parameters(),
    corrections: Corrections | None = None,
) -> FirstFrame:
    """Steps 2 to 4 on the first frame: RES, dot size, dot detection, grid assignment.

    Steps 2 (resolution), 3 (dots) and 4 (grid) of docs/method.md: RES and the dot size are
    estimated from the ROI unless ``params`` gives them, the dots are detected in the
    ROI's bounding box grown by a pitch, the corners are snapped onto dots, and the grid
    they span is assigned (:func:`~.grid.assign_grid`, or
    :func:`~.geometry.assign_projective` with ``params.geometry == "projective"``) with
    the corrections applied.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        The first frame, grey in [0, 1], bright paper and dark dots, indexed (row, col).
    corners : array-like of shape (4, 2)
        The four ROI corner dots as (row, col) px of ``image``, in any order, each within
        about a quarter pitch of its dot's centre. Integer coordinates are pixel centres;
        every corner must lie in ``0 <= row <= M - 1`` and ``0 <= col <= N - 1``.
    params : Parameters
        Uses ``res_px_per_mm``, ``pitch_mm``, ``dot_mm``, ``threshold``, ``geometry`` and
        ``base_m`` (``None`` values are estimated from this frame).
    corrections : Corrections, optional
        Deleted and forced nodes of the grid; a forced position is refined on ``image``
        first and kept as clicked where refinement fails.

    Returns
    -------
    FirstFrame
        RES, dot size, threshold, the snapped and ordered corners, the grid assignment
        and the dot strengths of frame 0.

    Raises
    ------
    ValueError
        An ROI off the image, not a convex quadrilateral or not on dots, too few dots
        for the strain base (the grid needs more than ``2 * base_m`` rows and columns),
        no grid found for RES, dots too small to locate, or a correction off the image,
        outside the grid or more than half a pitch from its node (one line each).
    """
    check_corners_inside(corners, image.shape)
    corrections = corrections or Corrections()
    check_forced_inside(corrections, image.shape)  # before any work on the frame
    ordered = order_corners(corners)
    span = np.linalg.norm(ordered - ordered.mean(axis=0), axis=1).max()
    mask = None
    if params.res_px_per_mm is None or params.dot_mm is None:
        mask = roi_mask(image.shape, ordered, margin=0.05 * span + 5)
    res = params.res_px_per_mm
    if res is None:
        res = resolution_from_roi(image, ordered, params.pitch_mm, mask=mask)
    pitch_px = res * params.pitch_mm
    dot_mm = params.dot_mm
    if dot_mm is None:
        dot_mm = estimate_dot_diameter(image, pitch_px, mask=mask) / res
        dot_mm = float(np.clip(dot_mm, 0.08 * params.pitch_mm, 0.65 * params.pitch_mm))
    lo = ordered.min(axis=0) - pitch_px
    hi = ordered.max(axis=0) + pitch_px
    det = detect_dots(
        image, res, dot_mm, pitch_mm=params.pitch_mm, threshold=params.threshold,
        bbox=(*lo, *hi),
    )  # fmt: skip
    snapped = snap_corners(
        ordered, det.positions, pitch_px, threshold_given=params.threshold is not None
    )
    forced = None
    if corrections.forced:
        starts = np.array([(y, x) for _, _, y, x in corrections.forced])
        refined, ok, _ = refine_subpixel(image, starts, 0.5 * dot_mm * res, pitch_px)
        # The user placed these by hand: keep the click where refinement cannot converge.
        forced = np.where(ok[:, None], refined, starts)
    # A bilinear patch between the corners misses dots on strongly tilted views.
    assign = assign_projective if params.geometry == "projective" else assign_grid
    assignment = assign(snapped, det.positions, pitch_px, corrections, forced)
    n_rows, n_cols = assignment.valid.shape
    m = params.base_m
    if n_rows <= 2 * m or n_cols <= 2 * m:
        raise ValueError(
            f"the ROI holds {n_rows} x {n_cols} dots, too few for a strain base of 2m = {2 * m}"
            f" pitches (need more than {2 * m} rows and columns); enlarge the ROI or lower "
            "--base-m"
        )
    # Each node's strength as tracking will measure it in later frames: on the whole image
    # and for the forced nodes too (the detections' come from a crop, without them).
    flat = assignment.positions.reshape(-1, 2)
    strength = np.full(len(flat), np.nan)
    good = assignment.valid.ravel()
    if good.any():
        _, _, st = refine_subpixel(image, flat[good], 0.5 * dot_mm * res, pitch_px)
        strength[good] = st
    asymmetry = dot_asymmetry(image, flat, 0.5 * dot_mm * res, strength)
    return FirstFrame(
        corners=snapped,
        res_px_per_mm=float(res),
        dot_mm=float(dot_mm),
        threshold=float(det.threshold),
        assignment=assignment,
        strength=strength.reshape(n_rows, n_cols),
        res_estimated=params.res_px_per_mm is None,
        dot_estimated=params.dot_mm is None,
        _pitch_mm=params.pitch_mm,
        image_shape=tuple(image.shape[:2]),
        asymmetry=asymmetry.reshape(n_rows, n_cols),
    )


def measure(tracks: Tracks, *, base_m: int | None = None) -> Analysis:
    """Steps 6 and 7 on tracked positions: mm, displacements, strains, Poisson's ratio.

    Steps 6 (strain) and 7 (Poisson) of docs/method.md, run by :func:`iter_analyze` after
    :func:`iter_track`, on tracks with the camera's motion removed, or on positions read
    back from a results folder. Invalid nodes are set to
    NaN first. The mm scale is ``params.res_px_per_mm`` when given, else the first
    frame's grid spacing over the pitch (:func:`~.strain.scale_from_grid`), with the
    origin at ``first.corners[0]``; with ``params.geometry == "projective"`` the grid's
    homography (:func:`~.geometry.fit_mapping`) replaces the single scale.

    Parameters
    ----------
    tracks : Tracks
        Tracked dot centres (row, col) px, their validity and strengths, the first
        frame's set-up (its corners give the mm origin, its ``image_shape`` the projective
        mapping's frame) and the parameters: ``res_px_per_mm``, ``pitch_mm``,
        ``geometry`` (with ``lens_distortion`` and ``lens_coefficients``), ``base_m`` and
        ``min_strain_fraction`` are used.
    base_m : int, optional
        The strain base (2m pitches) instead of ``tracks.params.base_m``: strains over
        another base with no tracking again (the analysis's parameters record it).

    Returns
    -------
    Analysis
        With the tracks' report as its ``tracking``.

    Raises
    ------
    ValueError
        No two neighbouring valid dots in the first frame to set the scale; with the
        projective geometry, too few first-frame dots for a homography (6), or a
        calibrated lens and no ``first.image_shape``.
    """
    params = tracks.params
    if base_m is not None and base_m != params.base_m:
        params = replace(params, base_m=base_m)
    first, valid = tracks.first, tracks.valid
    pos = np.where(valid[..., None], tracks.positions, np.nan)
    scale = params.res_px_per_mm or scale_from_grid(pos[0], params.pitch_mm)
    mapping = None
    if params.geometry == "projective":
        mapping = fit_mapping(pos[0], params, first.image_shape)
        strain = plane_strains(pos, mapping, params.base_m)
    else:
        strain = StrainResult.compute(pos, scale, first.corners[0], params.base_m)
    nu = poisson_ratio(strain.mean_x, strain.mean_y)
    noise = mean_strain_noise(strain.eps_y)
    fit = fit_poisson(strain.mean_y, nu, params.min_strain_fraction, noise=noise)
    slip = jaw_slip(strain.displacement_mm, valid)
    distance, prof_y = strain_profiles(strain.eps_y, strain.positions_mm)
    _, prof_x = strain_profiles(strain.eps_x, strain.positions_mm)
    return Analysis(
        params=params,
        first=first,
        positions=pos,
        valid=valid,
        strength=tracks.strength,
        scale_px_per_mm=float(scale),
        strain=strain,
        poisson=nu,
        fit=fit,
        slip_mm=slip,
        profile_distance_mm=distance,
        profile_y=prof_y,
        profile_x=prof_x,
        corrections=tracks.corrections,
        mapping=mapping,
        tracking=tracks.report,
        zncc=tracks.zncc,
        sigma_px=tracks.sigma_px,
    )


def iter_track(
    frames: Sequence[np.ndarray],
    corners: np.ndarray,
    params: Parameters = Parameters(),
    corrections: Corrections | None = None,
    *,
    on_frame: Callable[[int, np.ndarray], None] | None = None,
    on_tracked: Callable[[Tracks], None] | None = None,
) -> Generator[tuple[int, int], None, Tracks]:
    """Steps 2 to 5 over a sequence: frame 0 set up, every later frame tracked.

    Yields ``(frames_done, n_frames)`` after each frame, so that callers own the progress
    display. A source whose ``growing`` attribute is true (a folder a camera is still
    writing into, :class:`~napari_paperstrain.workflow.LiveFrames`) is read through its
    ``follow(start)`` iterator, which waits for each next frame and ends when the source
    does; ``n_frames`` is then the number of frames known so far.

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        Grey frames; a lazy :class:`~.io.FrameSequence` is read one frame at a time.
    corners : ndarray of shape (4, 2)
        The four ROI corner dots (row, col) in the first frame, in any order.
    params : Parameters
        The analysis parameters (:class:`Parameters`); ``None`` fields are
        estimated from the first frame.
    corrections : Corrections, optional
        Manual corrections of the first-frame grid.
    on_frame : callable, optional
        ``on_frame(i, frame)`` for every frame, in order, while it is in memory: whatever
        else the frames show (the reference plates, :class:`~.rig.PlateTracker`) is
        measured without a second read of the sequence.
    on_tracked : callable, optional
        ``on_tracked(tracks)`` once each frame is tracked, with the :class:`Tracks` of the
        frames so far (read-only views, no report yet): a live display of the strains
        measures them (:func:`measure`) as the sequence is tracked.

    Returns
    -------
    Tracks
        As the generator's return value (``StopIteration.value``); :func:`measure` turns
        them into an :class:`Analysis`.

    Raises
    ------
    ValueError
        No frames, no grid node left to track, a frame of another size than the first,
        or any error of :func:`setup_first_frame`.
    FrameError
        A frame of a :class:`~.io.FrameSequence` that cannot be read, at that frame.
    """
    n = len(frames)
    growing = bool(getattr(frames, "growing", False))
    if n == 0 and not growing:
        raise ValueError("the sequence holds no frames")
    image0 = np.asarray(frames[0])
    first = setup_first_frame(image0, corners, params, corrections)
    if not first.assignment.valid.any():
        # Nothing to track, and the tracker's search window would span no marker.
        raise ValueError(
            "no grid node is left to track: every node was deleted or has no dot; keep "
            "some nodes (remove deletions from the corrections, or reset them) or check "
            "the ROI and the threshold"
        )
    if on_frame is not None:
        on_frame(0, image0)
    shape0 = image0.shape
    rows = _Rows(first, params, corrections or Corrections(), n, growing)
    rows.put(0, first.assignment.positions, first.assignment.valid, first.strength, on_tracked)
    yield 1, max(n, len(frames))
    # The first frame's dot shapes and paper texture are the tracker's references.
    tracker = Tracker.from_first_frame(first, params.pitch_mm, image0, refine=params.refine)
    del image0  # keep one frame in memory at a time
    # The next frame is decoded in a thread while this one is analysed (a growing source
    # decodes each frame as it checks that its file is complete).
    later = frames.follow(1) if growing else prefetch(frames, start=1)
    for i, raw_frame in enumerate(later, start=1):
        frame = np.asarray(raw_frame)
        del raw_frame  # one reference: the frame is freed as soon as it is analysed
        if frame.shape != shape0:
            raise ValueError(
                f"frame {i} is {frame.shape[0]}x{frame.shape[1]} px but the first frame is "
                f"{shape0[0]}x{shape0[1]}; a sequence must hold frames of one size"
            )
        # Tracker.step tries the fast path first (track_fast), then the full search.
        found = tracker.step(frame)
        if on_frame is not None:
            on_frame(i, frame)
        del frame
        rows.put(i, *found, on_tracked)
        yield i + 1, max(n, len(frames))
    report = tracker.close()
    grid = first.assignment.valid.shape
    zncc, sigma = np.stack(tracker.zncc_history), np.stack(tracker.sigma_history)
    return rows.tracks(report, zncc.reshape(-1, *grid), sigma.reshape(-1, *grid, 2))


class _Rows:
    """Positions, validity and strengths per frame as they are tracked: room for ``n``
    frames, grown as needed for a growing source."""

    def __init__(
        self,
        first: FirstFrame,
        params: Parameters,
        corrections: Corrections,
        n: int,
        growing: bool,
    ) -> None:
        self.first, self.params, self.corrections = first, params, corrections
        self.growing, self.count = growing, 0
        shape = first.assignment.valid.shape
        rows = max(n, 16) if growing else n
        self.positions = np.full((rows, *shape, 2), np.nan)
        self.valid = np.zeros((rows, *shape), bool)
        self.strength = np.zeros((rows, *shape))

    def put(
        self,
        i: int,
        positions: np.ndarray,
        valid: np.ndarray,
        strength: np.ndarray,
        on_tracked: Callable[[Tracks], None] | None,
    ) -> None:
        if i == len(self.positions):  # a growing source: room for as many frames again
            self.positions = _doubled(self.positions, np.nan)
            self.valid = _doubled(self.valid, False)
            self.strength = _doubled(self.strength, 0.0)
        self.positions[i], self.valid[i], self.strength[i] = positions, valid, strength
        self.count = i + 1
        if on_tracked is not None:
            views = (_read_only(a[: self.count]) for a in self._arrays())
            on_tracked(Tracks(self.first, self.params, *views, corrections=self.corrections))

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.positions, self.valid, self.strength

    def tracks(self, report: TrackReport, zncc: np.ndarray, sigma_px: np.ndarray) -> Tracks:
        arrays = self._arrays()
        if self.growing:
            arrays = tuple(a[: self.count].copy() for a in arrays)
        return Tracks(self.first, self.params, *arrays, self.corrections, report, zncc, sigma_px)


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def _doubled(a: np.ndarray, fill: float | bool) -> np.ndarray:
    grown = np.full((2 * len(a), *a.shape[1:]), fill, a.dtype)
    grown[: len(a)] = a
    return grown


def iter_analyze(
    frames: Sequence[np.ndarray],
    corners: np.ndarray,
    params: Parameters = Parameters(),
    corrections: Corrections | None = None,
    on_frame: Callable[[int, np.ndarray], None] | None = None,
) -> Generator[tuple[int, int], None, Analysis]:
    """Analyse a sequence, yielding ``(frames_done, n_frames)`` after each frame.

    :func:`iter_track`, then :func:`measure`: the method from the first frame's pixels to
    Poisson's ratio, with no test rig (the workflow's ``run_analysis`` adds the plates
    and the machine's log between the two).

    Parameters
    ----------
    frames, corners, params, corrections, on_frame
        As :func:`iter_track`.

    Returns
    -------
    Analysis
        As the generator's return value (``StopIteration.value``); see :func:`analyze`.
    """
    tracks = yield from iter_track(frames, corners, params, corrections, on_frame=on_frame)
    return measure(tracks)


def analyze(
    frames: Sequence[np.ndarray],
    corners: np.ndarray,
    params: Parameters = Parameters(),
    corrections: Corrections | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Analysis:
    """Analyse a whole sequence: the method from the first frame's pixels to strain.

    Parameters
    ----------
    frames, corners, params, corrections
        As :func:`iter_analyze`.
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Returns
    -------
    Analysis
        Positions (px) and validity per frame and node, the strains
        (:class:`~.strain.StrainResult`: displacements, local and mean strains), Poisson's
        ratio per frame and its linear fit against the mean strain, the jaw slip and the
        strain profiles.

    Raises
    ------
    ValueError
        No frames, an ROI off the image or not on dots, too few dots for the strain base,
        a correction off the image or outside the grid, no node left to track, a frame of
        another size (one line each, naming the problem).

    Examples
    --------
    >>> from napari_paperstrain.engine import synth
    >>> seq = synth.demo_sequence(n_frames=6)  # 0 to 4 % strain, Poisson's ratio 0.25
    >>> a = analyze(seq.frames, seq.corners, Parameters(pitch_mm=seq.pitch_mm))
    >>> a.valid.shape  # frames, grid rows, grid columns
    (6, 15, 12)
    >>> bool(abs(a.strain.mean_y[-1] - seq.true_strain_y[-1]) < 20e-6)
    True
    >>> round(float(a.poisson[-1]), 2)
    0.25
    """
    gen = iter_analyze(frames, corners, params, corrections)
    while True:
        try:
            done, total = next(gen)
        except StopIteration as stop:
            return stop.value
        if progress is not None:
            progress(done, total)
