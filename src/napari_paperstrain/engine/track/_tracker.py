"""Tracking a whole sequence with a memory: gaps, jumps, fibres and the break.

Matching one frame to a prediction is :func:`~.track.match_frame`. :class:`Tracker`
predicts each frame and keeps what a real test needs on top of it:

* a marker lost for some frames (dust, a fibre, a reflection) is predicted, while it is
  lost, from its last position plus the displacement its neighbours made since then,
  so it is found again when it reappears; the gap is recorded and flagged;
* the velocity used for the prediction is frozen across a re-registered frame, so a
  one-off jump (the camera bumped) is not predicted to repeat;
* each frame the paper between the dots of the previous frame is compared with the new
  frame under the tracked motion (:func:`~.track.texture_similarity`). When it
  collapses while the dots matched, the grid was matched one or more whole pitches off
  (a jump by nearly a whole number of pitches); the grid is then re-registered with
  the texture deciding between the lattice shifts;
* a dot whose shape changed (:func:`~.track.dot_asymmetry`) or that disagrees with all
  its neighbours (:func:`~.track.outlier_nodes`) is flagged, not trusted;
* when the sample breaks (:func:`~.track.find_break`) tracking ends: that frame and
  all later ones are invalid and :attr:`TrackReport.break_frame` says where.

Each frame first takes the fast path (:mod:`._fast`: the nodes seen in the
previous frame refined from their predictions, the lost ones searched in windows) and
falls back to the full search of :func:`~.track.match_frame` when a seen node fails.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine._params import DotGeometry
from napari_paperstrain.engine.detect import dot_kernel
from napari_paperstrain.engine.track._fast import fast_match, local_texture_similarity
from napari_paperstrain.engine.track._fast import fill_smooth as _fill_smooth
from napari_paperstrain.engine.track._refine import CorrelationRefiner, refine_paraboloid
from napari_paperstrain.engine.track._registration import (
    compose_affine,
    fit_affine,
    texture_points,
)
from napari_paperstrain.engine.track._report import MarkerFlag, TrackReport
from napari_paperstrain.engine.track._search import (
    FrameMatch,
    distrusted,
    match_frame,
    maxima_near,
)
from napari_paperstrain.engine.track._trust import dot_asymmetry, find_break, outlier_nodes

if TYPE_CHECKING:
    from napari_paperstrain.engine._analysis import FirstFrame

__all__ = ["MarkerFlag", "TrackReport", "Tracker"]

# The texture similarity of a frame falling below this fraction of the previous frames'
# (while the dots matched) means the grid was matched whole pitches off.
TEXTURE_COLLAPSE = 0.5
# The texture check is used only on paper with this much similarity between frames.
MIN_TEXTURE = 0.3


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
    dots : DotGeometry
        RES, pitch and dot size of the first frame, and the threshold on the
        dot-filtered image it used.
    image : ndarray of shape (M, N), optional
        The first frame: its dot shapes and its paper texture are the references (without
        it the dot-asymmetry and texture checks are off, and ``refine="correlation"``
        measures with the dots).
    refine : {"correlation", "dots", "paraboloid"}
        How the trusted markers are finally measured
        (:class:`~napari_paperstrain.engine.track.CorrelationRefiner`), as
        ``Parameters.refine`` (whose default it shares).

    Attributes
    ----------
    zncc_history, sigma_history : list of ndarray (K,), (K, 2)
        Per frame, each marker's correlation with frame 0 and its displacement std
        (row, col) px; NaN where not measured by correlation (frame 0 included).

    Examples
    --------
    >>> from napari_paperstrain.engine import synth
    >>> from napari_paperstrain.engine._params import Parameters
    >>> from napari_paperstrain.engine._pipeline import setup_first_frame
    >>> seq = synth.tear_sequence(tear_frame=6)
    >>> params = Parameters(res_px_per_mm=22.0, dot_mm=0.25)
    >>> first = setup_first_frame(seq.frames[0], seq.corners, params)
    >>> tracker = Tracker.from_first_frame(first, params.pitch_mm, seq.frames[0])
    >>> steps = [tracker.step(frame) for frame in seq.frames[1:]]
    >>> tracker.close().break_frame
    6
    """

    def __init__(
        self,
        positions: np.ndarray,
        valid: np.ndarray,
        strength: np.ndarray,
        *,
        dots: DotGeometry,
        image: np.ndarray | None = None,
        refine: str = "correlation",
    ) -> None:
        self.shape = valid.shape
        self.dots = dots
        self.res, self.dot_mm, self.pitch_mm = dots.res_px_per_mm, dots.dot_mm, dots.pitch_mm
        self.pitch_px = dots.pitch_px
        self.threshold = dots.threshold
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
        self.refine = refine
        self.zncc_history = [np.full(len(pos), np.nan)]
        self.sigma_history = [np.full((len(pos), 2), np.nan)]
        self._correlation = None
        self._kernel = dot_kernel(dots.res_px_per_mm, dots.dot_mm)
        if image is not None and refine == "correlation":
            radius = dots.radius_px
            self._correlation = CorrelationRefiner(image, pos, self.pitch_px, radius)
        if image is not None:
            image = np.asarray(image)
            radius = 0.5 * dots.dot_mm * dots.res_px_per_mm
            kernel = dot_kernel(dots.res_px_per_mm, dots.dot_mm)
            maxima, _ = maxima_near(
                image,
                pos[self.tracked],
                kernel.shape[0] + int(self.pitch_px),
                kernel,
                dots.threshold,
                self.pitch_px,
            )
            none = np.full(len(pos), np.nan)
            self._remember_image(
                image, FrameMatch(pos, self.reference_strength, none, None, maxima, dots.threshold)
            )
            self.reference_asymmetry = dot_asymmetry(image, pos, radius, self.reference_strength)

    # ------------------------------------------------------------------ prediction
    @classmethod
    def from_first_frame(
        cls,
        first: FirstFrame,
        pitch_mm: float,
        image: np.ndarray | None = None,
        valid: np.ndarray | None = None,
        refine: str = "correlation",
    ) -> Tracker:
        """A tracker of the markers :func:`setup_first_frame` found.

        Parameters
        ----------
        first : FirstFrame
            The first frame's setup: its grid (``assignment.positions``, (R, C, 2)
            (row, col) px), dot strengths, threshold, RES and dot size.
        pitch_mm : float
            Grid pitch in mm, as given to :func:`setup_first_frame`
            (``params.pitch_mm``; the tracker's pitch in px is ``first.res_px_per_mm *
            pitch_mm``).
        image : ndarray of shape (M, N), optional
            Frame 0, grey in [0, 1]: its dot shapes and paper texture become the
            references of the dot-asymmetry and texture checks. Without it both checks
            are off for the whole sequence.
        valid : ndarray of shape (R, C), bool, optional
            Track only these of the first frame's markers (default:
            ``first.assignment.valid``, every node with a dot).
        refine : {"correlation", "dots", "paraboloid"}
            How the trusted markers are finally measured (``Parameters.refine``).

        Returns
        -------
        Tracker
            Ready for :meth:`step` on frame 1.
        """
        a = first.assignment
        return cls(
            a.positions,
            a.valid if valid is None else valid,
            first.strength,
            dots=DotGeometry(first.res_px_per_mm, pitch_mm, first.dot_mm, first.threshold),
            image=image,
            refine=refine,
        )

    def predict(self) -> np.ndarray:
        """Predicted (K, 2) positions in the next frame (NaN for untracked nodes).

        Returns
        -------
        ndarray of shape (K, 2)
            Seen nodes at their last position plus their velocity (smoothed over the grid
            where a node has none); lost nodes at their last position plus the displacement
            their neighbours made since; NaN for nodes not tracked.
        """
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
        """:func:`~.track.fast_match` from the nodes seen last frame, or None."""
        seen = np.isfinite(self.history[-1]).all(axis=1) & self.tracked
        return fast_match(
            image,
            pred,
            seen,
            self.reference_strength,
            dots=self.dots,
            grid_shape=self.shape,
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
            dots=self.dots,
            texture=texture,
            force_registration=force,
            grid_shape=self.shape,
        )

    def step(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Track one more frame.

        Parameters
        ----------
        image : ndarray of shape (M, N)
            The next frame of the sequence, grey in [0, 1], the size of the first frame
            (the caller checks it: :func:`iter_analyze` does).

        Returns
        -------
        positions : ndarray of shape (R, C, 2)
            Dot centres (row, col) px of the full frame; NaN where invalid.
        valid : ndarray of shape (R, C), bool
            Trusted markers: found, not weak, not asymmetric, consistent with their
            neighbours. All False in the break frame and after it.
        strength : ndarray of shape (R, C)
            Each node's dot strength in this frame (0 where no dot was refined).
        """
        frame = len(self.history)
        flags = np.zeros(len(self.tracked), np.uint8)
        self._path = "broken"
        if self.report.break_frame is not None:
            return self._broken(flags)
        image = np.asarray(image)
        prev, was = self.history[-1], self.valid_history[-1]
        match, sim = self._checked_match(image, prev)
        positions, valid = self._trusted_markers(match, flags, frame)
        g = (*self.shape, 2)
        if find_break(
            self.history[0].reshape(g),
            self.tracked.reshape(self.shape),
            positions.reshape(g),
            valid.reshape(self.shape),
            was.reshape(self.shape),
            self.pitch_px,
        ):
            self.report.break_frame = frame
            self._path = "broken"
            return self._broken(flags)
        odd = outlier_nodes(
            prev.reshape(g), positions.reshape(g), (was & valid).reshape(self.shape), self.pitch_px
        ).ravel()
        positions[odd] = np.nan
        valid &= ~odd
        flags[odd] |= np.uint8(MarkerFlag.INCONSISTENT)
        positions = self._measure(image, positions, valid)
        self._record_gaps(valid, was, frame, flags)
        self._follow(image, match, positions - prev, sim)
        self.last_seen[valid] = frame
        return self._finish(positions, match.strength, flags, valid)

    def _measure(self, image: np.ndarray, positions: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """The trusted markers' final positions (``refine``); ZNCC and std recorded."""
        k = len(positions)
        zncc, sigma = np.full(k, np.nan), np.full((k, 2), np.nan)
        if self._correlation is not None:
            positions, zncc, sigma = self._correlation.refine(image, positions, valid)
        elif self.refine == "paraboloid" and valid.any():
            fitted, ok = refine_paraboloid(image, positions[valid], self._kernel)
            sel = np.flatnonzero(valid)[ok]
            positions = positions.copy()
            positions[sel] = fitted[ok]
        self.zncc_history.append(zncc)
        self.sigma_history.append(sigma)
        return positions

    def _checked_match(self, image: np.ndarray, prev: np.ndarray) -> tuple[FrameMatch, float]:
        """The frame's match from the prediction, and its texture similarity to the last."""
        pred = self.predict()
        pred[~self.tracked] = np.nan
        match = self._match(image, pred)
        sim = self._similarity(image, prev, match)
        # The dots matched but the paper between them did not: the grid was matched whole
        # pitches off (a jump), so it is re-registered.
        if (
            match.registration is None
            and self._texture_typical >= MIN_TEXTURE
            and not sim >= TEXTURE_COLLAPSE * self._texture_typical
        ):
            match = self._match(image, pred, force=True)
            sim = self._similarity(image, prev, match)
        return match, sim

    def _similarity(self, image: np.ndarray, prev: np.ndarray, match: FrameMatch) -> float:
        both = np.isfinite(match.positions).all(axis=1) & np.isfinite(prev).all(axis=1)
        return self._texture_of(image, prev[both], match.positions[both])

    def _trusted_markers(
        self, match: FrameMatch, flags: np.ndarray, frame: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions and validity of the trusted markers; their flags set in ``flags``."""
        weak, asymmetric = distrusted(match, self.reference_strength, self.reference_asymmetry)
        positions = match.positions.copy()
        positions[weak | asymmetric] = np.nan
        valid = np.isfinite(positions).all(axis=1) & self.tracked
        found = np.isfinite(match.positions).all(axis=1)
        flags[self.tracked & ~found] |= np.uint8(MarkerFlag.NOT_FOUND)
        flags[weak] |= np.uint8(MarkerFlag.WEAK)
        flags[asymmetric] |= np.uint8(MarkerFlag.ASYMMETRIC)
        reg = match.registration
        if reg is not None:
            bits = MarkerFlag.REREGISTERED | (MarkerFlag.AMBIGUOUS if reg.ambiguous else 0)
            flags |= np.uint8(bits)
            self.report.reregistered.append((frame, tuple(float(s) for s in reg.shift)))
        return positions, valid

    def _record_gaps(
        self, valid: np.ndarray, was: np.ndarray, frame: int, flags: np.ndarray
    ) -> None:
        """Close the gaps of markers found again (flagged RECOVERED), open those just lost."""
        back = valid & (self.last_seen < frame - 1) & self.tracked
        flags[back] |= np.uint8(MarkerFlag.RECOVERED)
        for node in np.flatnonzero(back):
            first_lost = self._open_gap.pop(int(node), int(self.last_seen[node]) + 1)
            self.report.gaps.append(
                (*map(int, divmod(int(node), self.shape[1])), first_lost, frame)
            )
        for node in np.flatnonzero(self.tracked & ~valid & was):
            self._open_gap[int(node)] = frame

    def _follow(self, image: np.ndarray, match: FrameMatch, step: np.ndarray, sim: float) -> None:
        """Velocity, texture level and texture image for the next frame's prediction."""
        # Velocity frozen across a jump, so that it does not repeat.
        if match.registration is None:
            self.velocity = np.where(np.isfinite(step), step, self.velocity)
        # The running texture level follows every frame, re-registered ones too, so a
        # lasting change of light or focus does not re-register every later frame.
        if np.isfinite(sim):
            t = self._texture_typical
            self._texture_typical = sim if not np.isfinite(t) else 0.5 * (t + sim)
        if self._texture_values is not None:
            self._remember_image(image, match)

    def _broken(self, flags: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = len(self.tracked)
        self.zncc_history.append(np.full(k, np.nan))
        self.sigma_history.append(np.full((k, 2), np.nan))
        return self._finish(
            np.full((k, 2), np.nan), np.zeros(k), flags | np.uint8(MarkerFlag.BROKEN)
        )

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
        """The tracking report, once the last frame is tracked.

        Returns
        -------
        TrackReport
            The flags, re-registrations, gaps (those still open at the end with
            ``recovered_frame`` None), the break frame and how each frame was matched.
        """
        for node, first_lost in sorted(self._open_gap.items()):
            self.report.gaps.append((*map(int, divmod(node, self.shape[1])), first_lost, None))
        self._open_gap.clear()
        return self.report
