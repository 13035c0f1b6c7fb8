"""What the method produces: the first frame's set-up and the analysis of a sequence.

:class:`FirstFrame` is what frame 0 fixes for the whole sequence (made by
:func:`~napari_paperstrain.engine.setup_first_frame`); :class:`Tracks` is where each
grid node was found in every frame (made by :func:`~napari_paperstrain.engine.iter_track`);
:class:`Analysis` is what the tracks measure (made by
:func:`~napari_paperstrain.engine.measure`). They are apart from
the orchestrator so that the readers of an analysis (the result files, the rig, the
local strains) do not import the steps that make one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine._params import Parameters
from napari_paperstrain.engine.grid import Corrections, GridAssignment

if TYPE_CHECKING:
    from napari_paperstrain.engine.geometry import PlaneMapping
    from napari_paperstrain.engine.strain import PoissonFit, StrainResult
    from napari_paperstrain.engine.track import TrackReport

__all__ = ["Analysis", "FirstFrame", "Tracks"]


@dataclass(frozen=True)
class FirstFrame:
    """What the first frame fixes for the whole sequence.

    Made by :func:`setup_first_frame`; :meth:`~.track.Tracker.from_first_frame` and
    :func:`measure` read it.

    Attributes
    ----------
    corners : ndarray of shape (4, 2)
        The four ROI corners (row, col) px, ordered top-left, top-right, bottom-right,
        bottom-left (:func:`~.grid.order_corners`) and snapped onto their detected dots'
        sub-pixel centres. ``corners[0]`` is the origin of the mm coordinates (single
        scale; the projective geometry measures from grid node (0, 0)).
    res_px_per_mm : float
        RES, px per mm of the sample: the given ``Parameters.res_px_per_mm``, or the
        detection RES estimated from the ROI (:func:`~.detect.resolution_from_roi`).
        Without a given RES, :func:`measure` takes its mm scale from the first
        frame's assigned grid (:func:`~.strain.scale_from_grid`) instead, which differs
        slightly (by about 0.04 % on the demo).
    dot_mm : float
        Dot diameter in mm: the given one, or estimated and clipped to 0.08 to 0.65 pitch.
    threshold : float
        The threshold on the dot-filtered image used in the first frame (and by the
        tracker afterwards).
    assignment : GridAssignment
        The first-frame grid: ``positions`` (R, C, 2) px, ``valid`` (R, C) and the
        theoretical ``nodes`` (:class:`~.grid.GridAssignment`), corrections applied.
    strength : ndarray of shape (R, C)
        Each valid node's dot strength (correlation depth, see
        :func:`~.detect.refine_subpixel`); NaN at nodes without a dot.
    res_estimated, dot_estimated : bool
        Whether RES and the dot size were estimated (not given in the parameters).
    _pitch_mm : float
        The grid pitch in mm (``Parameters.pitch_mm``), used by :attr:`pitch_px`. A
        public field despite its leading underscore; default 1.0.
    image_shape : tuple of int (rows, cols), optional
        Shape of the first frame; the projective mapping (:func:`~.geometry.fit_mapping`)
        needs it. None only for a FirstFrame built by hand.
    asymmetry : ndarray of shape (R, C), optional
        Each dot's :func:`~.track.dot_asymmetry` (NaN without a dot): a fibre across a
        dot from the first frame on shows here (:func:`~.track.suspect_dots`), never
        in the tracking's flags.
    """

    corners: np.ndarray
    res_px_per_mm: float
    dot_mm: float
    threshold: float
    assignment: GridAssignment
    strength: np.ndarray
    res_estimated: bool
    dot_estimated: bool

    @property
    def pitch_px(self) -> float:
        """Grid pitch in px of the first frame."""
        return self.res_px_per_mm * self._pitch_mm

    _pitch_mm: float = 1.0
    image_shape: tuple[int, int] | None = None
    asymmetry: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Tracks:
    """Where each grid node was found in every frame: what tracking gives, before measuring.

    Made by :func:`~napari_paperstrain.engine.iter_track`; the rig's compensation
    (:func:`~napari_paperstrain.engine.rig.compensate_tracks`) gives new tracks with the
    camera's motion removed; :func:`~napari_paperstrain.engine.measure` turns tracks into
    an :class:`Analysis`.

    Attributes
    ----------
    first : FirstFrame
        The first frame's set-up.
    params : Parameters
        The parameters the sequence was tracked with.
    positions : ndarray of shape (F, R, C, 2)
        Dot centres (row, col) px of the full frame, per frame and grid node; NaN where a
        node was not found.
    valid : ndarray of shape (F, R, C), bool
        Whether each position is a trusted marker.
    strength : ndarray of shape (F, R, C)
        Each dot's strength (correlation depth).
    corrections : Corrections
        The user's corrections of the first-frame grid, as applied.
    report : TrackReport or None
        What tracking flagged: gaps, re-registered frames, the break.
    zncc : ndarray of shape (F, R, C), optional
        Each marker's zero-normalised correlation with frame 0 where subset correlation
        measured it (``Parameters.refine == "correlation"``), NaN elsewhere.
    sigma_px : ndarray of shape (F, R, C, 2), optional
        The correlated displacement's standard deviation (row, col) px, NaN elsewhere.
    """

    first: FirstFrame
    params: Parameters
    positions: np.ndarray
    valid: np.ndarray
    strength: np.ndarray
    corrections: Corrections = field(default_factory=Corrections)
    report: TrackReport | None = None
    zncc: np.ndarray | None = None
    sigma_px: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames tracked."""
        return self.positions.shape[0]


@dataclass
class Analysis:
    """The result of a whole sequence.

    Made by :func:`measure` (and :func:`analyze`, which adds ``tracking``); written to
    the result files by :func:`~.io.write_results`.

    Attributes
    ----------
    params : Parameters
        The parameters of the analysis, as given (``None`` fields were estimated: the
        values used are in ``first``).
    first : FirstFrame
        What the first frame fixed: corners, RES, dot size, threshold, the grid.
    positions : ndarray of shape (F, R, C, 2)
        Tracked dot centres (row, col) px per frame and grid node; NaN where invalid.
    valid : ndarray of shape (F, R, C), bool
        Whether each position is a trusted marker.
    strength : ndarray of shape (F, R, C)
        Dot strengths (correlation depth) as tracked.
    scale_px_per_mm : float
        The mm scale used (eq. 4): the given RES, or the first frame's grid spacing over
        the pitch.
    strain : StrainResult
        mm positions, displacements, local strains and the mean strains Sx, Sy.
    poisson : ndarray of shape (F,)
        Poisson's ratio per frame, ``-Sx / Sy`` (eq. 9); NaN where Sy is zero.
    fit : PoissonFit
        The linear fit of nu against Sy (Fig. 6); its intercept is nu0.
    slip_mm : ndarray of shape (F,)
        The jaw slip: the bottom row's y displacement at its middle, mm.
    profile_distance_mm : ndarray of shape (R,)
        Distance of each grid row from the bottom row in the first frame (Fig. 5).
    profile_y, profile_x : ndarray of shape (F, R)
        Mean ``eps_y`` and ``eps_x`` of each grid row per frame (Fig. 5).
    corrections : Corrections
        The user's corrections of the first-frame grid, as applied.
    mapping : PlaneMapping or None
        The pixel-to-mm mapping of ``params.geometry == "projective"`` (None: one scale).
    tracking : TrackReport or None
        What tracking flagged: flags, gaps, re-registered frames, the break (None for
        tracks without a report).
    zncc : ndarray of shape (F, R, C) or None
        Each marker's zero-normalised correlation with frame 0 where subset correlation
        measured it (``params.refine == "correlation"``), NaN elsewhere; None when the
        tracks carry none.
    sigma_px : ndarray of shape (F, R, C, 2) or None
        The correlated displacement's standard deviation (row, col) px, NaN elsewhere.
    """

    params: Parameters
    first: FirstFrame
    positions: np.ndarray
    valid: np.ndarray
    strength: np.ndarray
    scale_px_per_mm: float
    strain: StrainResult
    poisson: np.ndarray
    fit: PoissonFit
    slip_mm: np.ndarray
    profile_distance_mm: np.ndarray
    profile_y: np.ndarray
    profile_x: np.ndarray
    corrections: Corrections = field(default_factory=Corrections)
    mapping: PlaneMapping | None = None
    tracking: TrackReport | None = None
    zncc: np.ndarray | None = None
    sigma_px: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames analysed."""
        return self.positions.shape[0]

    @property
    def grid_shape(self) -> tuple[int, int]:
        """The dot grid's (n_rows, n_cols)."""
        return self.positions.shape[1:3]

    @property
    def tracks(self) -> Tracks:
        """The tracks this analysis measured, to measure them again (another base, the
        camera's motion removed) without tracking again."""
        return Tracks(
            first=self.first,
            params=self.params,
            positions=self.positions,
            valid=self.valid,
            strength=self.strength,
            corrections=self.corrections,
            report=self.tracking,
            zncc=self.zncc,
            sigma_px=self.sigma_px,
        )
