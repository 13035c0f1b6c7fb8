"""Tracking a whole sequence with a memory: gaps, jumps, fibres and the break.

:func:`~.track.track_frame` sees only the last two frames. :class:`Tracker` keeps what a
real test needs on top of it:

* a marker lost for some frames (dust, a fibre, a reflection) is predicted, while it is
  lost, from its last position plus the displacement its neighbours made since then,
  so it is found again when it reappears; the gap is recorded and flagged;
* the velocity used for the prediction is frozen across a re-registered frame, so a
  one-off jump (the camera bumped) is not predicted to repeat;
* each frame the paper between the dots of the previous frame is compared with the new
  frame under the tracked motion (:func:`~.registration.texture_similarity`). When it
  collapses while the dots matched, the grid was matched one or more whole pitches off
  (a jump by nearly a whole number of pitches); the grid is then re-registered with
  the texture deciding between the lattice shifts;
* a dot whose shape changed (:func:`~.quality.dot_asymmetry`) or that disagrees with all
  its neighbours (:func:`~.quality.outlier_nodes`) is flagged, not trusted;
* when the sample breaks (:func:`~.quality.find_break`) tracking ends: that frame and
  all later ones are invalid and :attr:`TrackReport.break_frame` says where.

Each frame first takes the fast path (:mod:`.tracker_fast`: the nodes seen in the
previous frame refined from their predictions, the lost ones searched in windows) and
falls back to the full search of :func:`~.track.match_frame` when a seen node fails.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from .dots import dot_kernel
from .quality import dot_asymmetry, find_break, outlier_nodes
from .registration import compose_affine, fit_affine, texture_points
from .track import FrameMatch, _maxima_near, match_frame, trusted
from .tracker_fast import fast_match, local_texture_similarity
from .tracker_fast import fill_smooth as _fill_smooth

__all__ = ["MarkerFlag", "TrackReport", "Tracker"]

# The texture similarity of a frame falling below this fraction of the previous frames'
# (while the dots matched) means the grid was matched whole pitches off.
TEXTURE_COLLAPSE = 0.5
# The texture check is used only on paper with this much similarity between frames.
MIN_TEXTURE = 0.3


class MarkerFlag(enum.IntFlag):
    """Why a marker is invalid, or what happened to it, in one frame (bits of a uint8)."""

    NOT_FOUND = 1  #: no dot within half a pitch of the prediction
    WEAK = 2  #: much fainter than in the first frame: hidden
    ASYMMETRIC = 4  #: its shape changed: a fibre or dust across it
    INCONSISTENT = 8  #: its motion disagrees with all its neighbours'
    RECOVERED = 16  #: found again after a gap
    REREGISTERED = 32  #: the whole grid was re-registered in this frame
    AMBIGUOUS = 64  #: the re-registration could not tell whole-pitch shifts apart
    BROKEN = 128  #: the sample broke at or before this frame


@dataclass
class TrackReport:
    """What happened during tracking, for the summary and the user.

    Attributes
    ----------
    flags : ndarray of shape (F, R, C), uint8
        :class:`MarkerFlag` bits per marker per frame.
    reregistered : list of (frame, (d_row, d_col))
        Frames where the whole grid was re-registered, with the shift found, px.
    gaps : list of (grid_row, grid_col, first_lost_frame, recovered_frame or None)
    break_frame : int or None
        The frame at which the sample broke; tracking ended there.
    paths : list of str
        How each frame was matched: ``"first"`` (frame 0), ``"fast"`` (every tracked
        node refined from its prediction), ``"windows"`` (the nodes seen in the previous
        frame refined from their predictions, the lost ones searched in windows),
        ``"search"`` (the full search, re-registering when needed) or ``"broken"``.
    """

    flags: np.ndarray
    reregistered: list[tuple[int, tuple[float, float]]] = field(default_factory=list)
    gaps: list[tuple[int, int, int, int | None]] = field(default_factory=list)
    break_frame: int | None = None
    paths: list[str] = field(default_factory=lambda: ["first"])

    @property
    def last_valid_frame(self) -> int:
        """The last frame tracked before the break (the last frame without a break)."""
        n = self.flags.shape[0]
        return n - 1 if self.break_frame is None else self.break_frame - 1


def _with_ring(grid: np.ndarray) -> np.ndarray:
    """The (R, C, 2) grid grown by one linearly extrapolated node on every side."""
    for axis in (0, 1):
        g = np.moveaxis(grid, axis, 0)
        if g.shape[0] >= 2:
            g = np.concatenate([2 * g[:1] - g[1:2], g, 2 * g[-1:] - g[-2:-1]])
        grid = np.moveaxis(g, 0, axis)
    return grid


class Tracker:
    """Track the grid of a first frame through the following frames.

    Parameters
    ----------
    positions, valid, strength : ndarray of shape (R, C, 2), (R, C), (R, C)
        The first frame's grid (:class:`~.grid.GridAssignment`) and dot strengths.
    threshold : float
        On the dot-filtered image, as used in the first frame.
    res_px_per_mm, dot_mm, pitch_mm : float
    image : ndarray of shape (M, N), optional
        The first frame: its dot shapes and its paper texture are the references.

    Examples
    --------
    >>> from napari_paperstrain.engine import synth_events
    >>> from napari_paperstrain.engine.params import Parameters
    >>> from napari_paperstrain.engine.pipeline import setup_first_frame
    >>> seq = synth_events.tear_sequence(tear_frame=6)
    >>> params = Parameters(res_px_per_mm=22.0, dot_mm=0.25)
    >>> first = setup_first_frame(seq.frames[0], seq.corners, params)
    >>> a = first.assignment
    >>> tracker = Tracker(a.positions, a.valid, first.strength, first.threshold,
    ...                   first.res_px_per_mm, first.dot_mm, params.pitch_mm, seq.frames[0])
    >>> steps = [tracker.step(frame) for frame in seq.frames[1:]]
    >>> tracker.close().break_frame
    6
    """

    def __init__(
        self,
        positions: np.ndarray,
        valid: np.ndarray,
        strength: np.ndarray,
        threshold: float,
        res_px_per_mm: float,
        dot_mm: float,
        pitch_mm: float,
        image: np.ndarray | None = None,
    ) -> None:
        self.shape = valid.shape
        self.res, self.dot_mm, self.pitch_mm = res_px_per_mm, dot_mm, pitch_mm
        self.pitch_px = res_px_per_mm * pitch_mm
        self.threshold = threshold
        self.tracked = valid.ravel().copy()  # only the first frame's markers are tracked
        pos = np.where(valid[..., None], positions, np.nan).reshape(-1, 2)
        self.history = [pos]
        self.valid_history = [self.tracked.copy()]
        self.last_seen = np.where(self.tracked, 0, -1)
        self.velocity = np.full_like(pos, np.nan)
        self.reference_strength = np.asarray(strength, float).ravel()
        self.reference_asymmetry = None
        self.report = TrackReport(np.zeros((1, *self.shape), np.uint8))
        self._open_gap: dict[int, int] = {}
        self._path = "first"  # how the current frame is being matched
        # Of the previous frame only the paper between the dots is kept: its pixels and
        # their values, not the frame.
        self._texture_values: np.ndarray | None = None
        self._texture_points = np.zeros((0, 2), int)
        self._texture_typical = np.nan
        if image is not None:
            image = np.asarray(image)
            radius = 0.5 * dot_mm * res_px_per_mm
            kernel = dot_kernel(res_px_per_mm, dot_mm)
            maxima, _ = _maxima_near(
                image,
                pos[self.tracked],
                kernel.shape[0] + int(self.pitch_px),
                kernel,
                threshold,
                self.pitch_px,
            )
            none = np.full(len(pos), np.nan)
            self._remember_image(
                image, FrameMatch(pos, self.reference_strength, none, None, maxima, threshold)
            )
            self.reference_asymmetry = dot_asymmetry(image, pos, radius, self.reference_strength)

    # ------------------------------------------------------------------ prediction
    def predict(self) -> np.ndarray:
        """Predicted (K, 2) positions in the next frame (NaN for untracked nodes)."""
        prev = self.history[-1]
        seen = np.isfinite(prev).all(axis=1)
        velocity = (
            _fill_smooth(
                np.nan_to_num(self.velocity), np.isfinite(self.velocity).all(1) & seen, self.shape
            )
            if seen.any()
            else np.zeros_like(prev)
        )
        pred = np.where(seen[:, None], prev + velocity, np.nan)
        lost = self.tracked & ~seen
        for f0 in np.unique(self.last_seen[lost]):
            nodes = lost & (self.last_seen == f0)
            then = self.history[f0]
            both = seen & np.isfinite(then).all(axis=1)
            if both.any():
                # The displacement the neighbours made since this node was last seen.
                moved = np.where(both[:, None], pred - then, 0.0)
                moved = _fill_smooth(moved, both, self.shape)
            else:
                moved = np.zeros_like(then)
            pred[nodes] = then[nodes] + moved[nodes]
        return pred

    # ------------------------------------------------------------------ texture
    def _remember_image(self, image: np.ndarray, match: FrameMatch) -> None:
        good = np.isfinite(match.positions).all(axis=1)
        radius = 0.5 * self.dot_mm * self.res
        # The printed grid may go on beyond the tracked nodes: its next ring of dots,
        # extrapolated, is kept out of the texture too (dots match at every lattice shift).
        ring = _with_ring(match.positions.reshape(*self.shape, 2)).reshape(-1, 2)
        ring = ring[np.isfinite(ring).all(axis=1)]
        dots = np.concatenate([ring, np.asarray(match.maxima, float).reshape(-1, 2)])
        self._texture_points = texture_points(
            image.shape, match.positions[good], dots, radius, self.pitch_px
        )
        rows, cols = self._texture_points.T
        # Gathered first, then converted: a float64 frame is never copied whole.
        self._texture_values = np.asarray(image)[rows, cols].astype(np.float32)

    def _texture_of(self, image: np.ndarray, src: np.ndarray, dst: np.ndarray) -> float:
        if self._texture_values is None or len(src) < 3:
            return float("nan")
        motion = fit_affine(src, dst)
        return local_texture_similarity(self._texture_values, image, self._texture_points, motion)

    # ------------------------------------------------------------------ one frame
    def _fast(self, image: np.ndarray, pred: np.ndarray) -> tuple[FrameMatch, str] | None:
        """:func:`~.tracker_fast.fast_match` from the nodes seen last frame, or None."""
        seen = np.isfinite(self.history[-1]).all(axis=1) & self.tracked
        return fast_match(
            image,
            pred,
            seen,
            self.reference_strength,
            self.threshold,
            self.res,
            self.dot_mm,
            self.pitch_mm,
            self.shape,
        )

    def _match(self, image: np.ndarray, pred: np.ndarray, force: bool = False) -> FrameMatch:
        fast = None if force else self._fast(image, pred)
        if fast is not None:
            self._path = fast[1]
            return fast[0]
        self._path = "search"
        prev = self.history[-1]
        seen = np.isfinite(prev).all(axis=1) & np.isfinite(pred).all(axis=1)
        texture = None
        if self._texture_values is not None and seen.sum() >= 3:
            base = fit_affine(prev[seen], pred[seen])

            def texture(affine: np.ndarray) -> float:
                # Previous frame -> prediction -> the candidate motion onto the new frame.
                motion = compose_affine(affine, base)
                return local_texture_similarity(
                    self._texture_values, image, self._texture_points, motion
                )

        return match_frame(
            image,
            pred,
            self.res,
            self.dot_mm,
            self.pitch_mm,
            self.threshold,
            texture,
            force,
            self.shape,
        )

    def step(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Track one more frame.

        Returns
        -------
        positions : ndarray of shape (R, C, 2)
            NaN where invalid.
        valid : ndarray of shape (R, C), bool
        strength : ndarray of shape (R, C)
        """
        frame = len(self.history)
        k = len(self.tracked)
        flags = np.zeros(k, np.uint8)
        self._path = "broken"
        if self.report.break_frame is not None:
            return self._finish(
                np.full((k, 2), np.nan), np.zeros(k), flags | np.uint8(MarkerFlag.BROKEN)
            )
        image = np.asarray(image)
        pred = self.predict()
        pred[~self.tracked] = np.nan
        match = self._match(image, pred)
        prev = self.history[-1]
        found = np.isfinite(match.positions).all(axis=1)
        both = found & np.isfinite(prev).all(axis=1)
        sim = self._texture_of(image, prev[both], match.positions[both])
        if (
            match.registration is None
            and self._texture_typical >= MIN_TEXTURE
            and not sim >= TEXTURE_COLLAPSE * self._texture_typical
        ):
            match = self._match(image, pred, force=True)
            found = np.isfinite(match.positions).all(axis=1)
            both = found & np.isfinite(prev).all(axis=1)
            sim = self._texture_of(image, prev[both], match.positions[both])
        weak, asymmetric = trusted(match, self.reference_strength, self.reference_asymmetry)
        positions = match.positions.copy()
        positions[weak | asymmetric] = np.nan
        valid = np.isfinite(positions).all(axis=1) & self.tracked
        flags[self.tracked & ~found] |= np.uint8(MarkerFlag.NOT_FOUND)
        flags[weak] |= np.uint8(MarkerFlag.WEAK)
        flags[asymmetric] |= np.uint8(MarkerFlag.ASYMMETRIC)
        reg = match.registration
        if reg is not None:
            bits = MarkerFlag.REREGISTERED | (MarkerFlag.AMBIGUOUS if reg.ambiguous else 0)
            flags |= np.uint8(bits)
            self.report.reregistered.append((frame, tuple(float(s) for s in reg.shift)))
        was = self.valid_history[-1]
        g = (*self.shape, 2)
        ref = self.history[0].reshape(g)
        if find_break(
            ref,
            self.tracked.reshape(self.shape),
            positions.reshape(g),
            valid.reshape(self.shape),
            was.reshape(self.shape),
            self.pitch_px,
        ):
            self.report.break_frame = frame
            self._path = "broken"
            return self._finish(
                np.full((k, 2), np.nan), np.zeros(k), flags | np.uint8(MarkerFlag.BROKEN)
            )
        odd = outlier_nodes(
            prev.reshape(g), positions.reshape(g), (was & valid).reshape(self.shape), self.pitch_px
        ).ravel()
        positions[odd] = np.nan
        valid &= ~odd
        flags[odd] |= np.uint8(MarkerFlag.INCONSISTENT)
        back = valid & (self.last_seen < frame - 1) & self.tracked
        flags[back] |= np.uint8(MarkerFlag.RECOVERED)
        for node in np.flatnonzero(back):
            first_lost = self._open_gap.pop(int(node), int(self.last_seen[node]) + 1)
            self.report.gaps.append(
                (*map(int, divmod(int(node), self.shape[1])), first_lost, frame)
            )
        for node in np.flatnonzero(self.tracked & ~valid & was):
            self._open_gap[int(node)] = frame
        # Velocity from frame to frame, frozen across a jump so that it does not repeat.
        if reg is None:
            step = positions - prev
            self.velocity = np.where(np.isfinite(step), step, self.velocity)
        # The running texture level follows every frame, re-registered ones too, so a
        # lasting change of light or focus does not re-register every later frame.
        if np.isfinite(sim):
            t = self._texture_typical
            self._texture_typical = sim if not np.isfinite(t) else 0.5 * (t + sim)
        if self._texture_values is not None:
            self._remember_image(image, match)
        self.last_seen[valid] = frame
        return self._finish(positions, match.strength, flags, valid)

    def _finish(
        self,
        positions: np.ndarray,
        strength: np.ndarray,
        flags: np.ndarray,
        valid: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        valid = np.isfinite(positions).all(axis=1) if valid is None else valid
        self.history.append(positions)
        self.valid_history.append(valid)
        self.report.flags = np.concatenate([self.report.flags, flags.reshape(1, *self.shape)])
        self.report.paths.append(self._path)
        s = self.shape
        return positions.reshape(*s, 2), valid.reshape(s), np.asarray(strength).reshape(s)

    def close(self) -> TrackReport:
        """The report, with the gaps still open at the end (``recovered_frame`` None)."""
        for node, first_lost in sorted(self._open_gap.items()):
            self.report.gaps.append((*map(int, divmod(node, self.shape[1])), first_lost, None))
        self._open_gap.clear()
        return self.report
