"""Step 4: track the grid through every frame in a worker thread, with progress and cancel.

The tracked markers are coloured by what tracking saw (the ``flags`` of markers.csv, also
in the layer's ``features``): green valid, blue found again after a gap, orange hidden or
distrusted (dust, a fibre across the dot: drawn where interpolated), red not found.

The workflow's :func:`~napari_paperstrain.workflow.iter_run`, the run sequence that the
command line and projects call too, is a generator, so it runs unchanged in napari's
``thread_worker``: each ``yield`` moves the progress bar
and gives the user a chance to cancel. Layers change only in the worker's signals,
which Qt delivers on the GUI thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from napari.qt.threading import GeneratorWorker, thread_worker
from napari.utils.notifications import show_error, show_info, show_warning
from qtpy.QtWidgets import QHBoxLayout, QLabel, QProgressBar, QPushButton, QVBoxLayout, QWidget

from napari_paperstrain.engine import Analysis
from napari_paperstrain.engine.io import analysis_warnings, marker_flags
from napari_paperstrain.engine.track import MarkerFlag
from napari_paperstrain.gui._messages import in_gui_terms
from napari_paperstrain.gui._plate_pass import PlatePass
from napari_paperstrain.gui._state import (
    MAXIMA_LAYER,
    ROLE_KEY,
    TRACKED_LAYER,
    TRACKS_LAYER,
    AnalysisState,
    upsert_layer,
)
from napari_paperstrain.gui._summary import fit_text
from napari_paperstrain.workflow import RigOptions, RunResult, iter_run

if TYPE_CHECKING:
    import napari

__all__ = ["TrackWidget", "marker_points", "point_colours"]


# Point colours (RGBA). Hidden by dust or a fibre, or out of step with the neighbours:
# the marker's dot is there but not trusted; not found: no dot at all.
VALID_COLOUR = (0.2, 1.0, 0.2, 1.0)
RECOVERED_COLOUR = (0.2, 0.8, 1.0, 1.0)
DISTRUSTED_COLOUR = (1.0, 0.6, 0.0, 1.0)
INVALID_COLOUR = (1.0, 0.2, 0.2, 1.0)
_BAR_INTERVAL_S = 0.25
_DISTRUSTED = MarkerFlag.WEAK | MarkerFlag.ASYMMETRIC | MarkerFlag.INCONSISTENT


def _gap_positions(positions: np.ndarray, valid: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """Positions of markers inside a gap, interpolated in time between the valid frames
    on either side (NaN where ``usable`` is False or the gap is not closed)."""
    out = np.full(positions.shape, np.nan)
    frames = np.arange(valid.shape[0])
    for r, c in zip(*np.nonzero(usable.any(axis=0)), strict=True):
        seen = np.flatnonzero(valid[:, r, c])
        if len(seen) < 2:
            continue
        inside = usable[:, r, c] & (frames > seen[0]) & (frames < seen[-1])
        for k in range(2):
            out[inside, r, c, k] = np.interp(frames[inside], seen, positions[seen, r, c, k])
    return out


def marker_points(analysis: Analysis, stack: bool = True) -> tuple[np.ndarray, pd.DataFrame]:
    """Tracked markers as points (frame, row, col) with their grid node and flags as features.

    Every valid marker is a point. A marker lost for some frames and found again is drawn
    in those frames too, so the user sees what was flagged (a fibre across the dot, say):
    at the position interpolated in time between its valid frames, for display only
    (``valid`` False; no result file holds that position).

    Parameters
    ----------
    analysis : Analysis
    stack : bool
        Prefix the frame index (for a 3-D stack layer).

    Returns
    -------
    points : ndarray (K, 3) or (K, 2)
        One point per marker per frame where it has a position, or a gap position.
    features : DataFrame
        ``frame``, ``grid_row``, ``grid_col``, ``valid``, ``flags`` (the
        :class:`~napari_paperstrain.engine.track.MarkerFlag` bits of markers.csv), and
        ``zncc`` and ``sigma_px`` (the subset correlation with frame 0 and the
        displacement's std, px, as in markers.csv; NaN where not measured by correlation)
        per point.
    """
    flags = marker_flags(analysis)
    valid = analysis.valid & np.isfinite(analysis.positions).all(axis=-1)
    # Frames from the break on hold no sample to show, nor do nodes never tracked.
    lost = ~valid & valid[0] & (flags & np.uint8(MarkerFlag.BROKEN) == 0)
    gap = _gap_positions(analysis.positions, valid, lost)
    pos = np.where(valid[..., None], analysis.positions, gap)
    f, r, c = np.nonzero(np.isfinite(pos).all(axis=-1))
    yx = pos[f, r, c]
    points = np.column_stack([f, yx]) if stack else yx
    features = pd.DataFrame(
        {
            "frame": f,
            "grid_row": r,
            "grid_col": c,
            "valid": valid[f, r, c],
            "flags": flags[f, r, c].astype(int),
            "zncc": _per_marker(analysis.zncc, f, r, c),
            "sigma_px": _per_marker(_rms(analysis.sigma_px), f, r, c),
        }
    )
    return points, features


def _rms(sigma: np.ndarray | None) -> np.ndarray | None:
    # One figure per marker, as markers.csv's sigma_px: the RMS of the row and col std.
    return None if sigma is None else np.sqrt(np.mean(np.square(sigma), axis=-1))


def _per_marker(values: np.ndarray | None, f, r, c) -> np.ndarray:
    if values is None:
        return np.full(len(f), np.nan)
    return np.asarray(values, float)[f, r, c]


def point_colours(features: pd.DataFrame) -> np.ndarray:
    """(K, 4) RGBA per point: valid, recovered after a gap, distrusted (fibre, dust), lost."""
    flags = features["flags"].to_numpy().astype(int)
    valid = features["valid"].to_numpy().astype(bool)
    colours = np.tile(np.array(INVALID_COLOUR), (len(flags), 1))
    colours[~valid & (flags & int(_DISTRUSTED) != 0)] = DISTRUSTED_COLOUR
    colours[valid] = VALID_COLOUR
    colours[valid & (flags & int(MarkerFlag.RECOVERED) != 0)] = RECOVERED_COLOUR
    return colours


class TrackWidget(QWidget):
    """Track and Cancel buttons, a progress bar, and the tracked-marker layers.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    before_start : callable, optional
        Called before a run to bring the state up to date (e.g. a pending preview);
        returning False refuses the run (it has told the user why).
    plate_options : callable, optional
        The plate settings on screen; plates drawn before a run are followed in it.
    """

    def __init__(
        self,
        viewer: napari.viewer.Viewer,
        state: AnalysisState,
        before_start: Callable[[], bool] | None = None,
        plate_options: Callable[[], RigOptions | None] | None = None,
    ) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self._before_start = before_start
        self._plate_options = plate_options
        self._plates: PlatePass | None = None
        self.worker: GeneratorWorker | None = None
        self.last_run_seconds = float("nan")
        self._shown_at = 0.0  # when the progress bar last changed
        self._done = 0  # frames the running worker has tracked
        self._t0 = 0.0

        self.track_button = QPushButton("Track all frames")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.bar = QProgressBar()
        self.bar.setFormat("%v / %m frames")
        self.status = QLabel("")
        self.status.setWordWrap(True)
        row = QHBoxLayout()
        row.addWidget(self.track_button)
        row.addWidget(self.cancel_button)
        layout = QVBoxLayout(self)
        layout.addLayout(row)
        layout.addWidget(self.bar)
        layout.addWidget(self.status)

        self.track_button.clicked.connect(self.start)
        self.cancel_button.clicked.connect(self.cancel)

    def start(self) -> GeneratorWorker | None:
        """Start tracking with the current ROI, parameters and corrections.

        Returns
        -------
        GeneratorWorker or None
            The running worker (None if the inputs are incomplete; the user is told why).
        """
        if self.worker is not None:
            return self.worker
        if self._before_start is not None and not self._before_start():
            return None  # e.g. invalid parameters on screen: the user has been told
        s = self.state
        if s.image_layer is None or s.corners is None:
            show_error("cannot track: choose the frames and click the 4 ROI corners first")
            return None
        frames = s.frames()
        # Connecting "errored" here also stops napari re-raising the error in the GUI
        # thread: the user gets the one-line notification, not a traceback dialog.
        connect = {
            "yielded": self._on_yielded,
            "returned": self._on_returned,
            "errored": self._on_errored,
            "aborted": self._on_aborted,
            "finished": self._on_finished,
        }
        # Plates drawn already are followed in the same pass (_plate_pass).
        options = None if self._plate_options is None else self._plate_options()
        self._plates = PlatePass(options, len(frames))
        on_frame = self._plates.step if self._plates.active else None
        # The plates are applied in their own step, to the markers tracked here.
        worker = thread_worker(iter_run, start_thread=False, connect=connect)(
            frames, s.corners, s.params, corrections=s.corrections, on_frame=on_frame
        )
        self.worker = worker
        self.bar.setRange(0, len(frames))
        self.bar.setValue(0)
        self._done, self._shown_at = 0, time.perf_counter()
        self.track_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.status.setText(f"Tracking {len(frames)} frames...")
        self._t0 = time.perf_counter()
        worker.start()
        return worker

    def cancel(self) -> None:
        """Ask the worker to stop after the frame it is tracking."""
        if self.worker is not None:
            self.worker.quit()
            self.status.setText("Cancelling...")

    def _on_yielded(self, value: tuple[int, int]) -> None:
        done, total = value
        self._done = done
        now = time.perf_counter()
        # QProgressBar repaints at once on every new value, the window with it: a few
        # times a second is progress enough, where every frame stalled the event loop.
        if done < total and now - self._shown_at < _BAR_INTERVAL_S:
            return
        self._shown_at = now
        self.bar.setValue(done)

    def _on_returned(self, run: RunResult) -> None:
        analysis = run.analysis
        self.last_run_seconds = time.perf_counter() - self._t0
        if not self.state.run_frames_shown():
            # Drawn over other frames (or flattened, with none) they would mislead.
            message = (
                "Tracking finished, but its frames were closed or replaced meanwhile: its "
                "results are not shown; track again"
            )
            self.status.setText(message)
            show_warning(f"paperstrain: {message}")
            return
        self.add_layers(analysis)
        if MAXIMA_LAYER in self.viewer.layers:
            # The tracked markers show what was found; the maxima preview would follow
            # every frame step (a detection and a redraw each). Ticked, it shows again.
            self.viewer.layers[MAXIMA_LAYER].visible = False
        self.state.set_analysis(analysis)
        if self._plates is not None:
            self._plates.analysis = analysis
        self.state.plate_pass = self._plates
        n = int(analysis.valid.sum())
        fit = fit_text(analysis)
        if not np.isfinite(analysis.fit.intercept):
            fit = "no Poisson fit (see the warning)"  # said once, by the warning below
        self.status.setText(
            f"Tracked {n} marker positions in {analysis.n_frames} frames "
            f"({self.last_run_seconds:.1f} s); {fit}"
        )
        show_info(f"paperstrain: tracking done, {fit}")
        for note in analysis_warnings(analysis):
            show_warning(f"paperstrain: {note}")

    def _on_errored(self, exc: Exception) -> None:
        message = in_gui_terms(" ".join(str(exc).split()) or type(exc).__name__)
        self.status.setText(f"Tracking failed: {message}")
        show_error(f"Tracking failed: {message}")

    def _on_aborted(self) -> None:
        kept = "the previous results are kept" if self.state.analysis else "no results yet"
        self.status.setText(f"Tracking cancelled; {kept}.")

    def _on_finished(self) -> None:
        self.bar.setValue(self._done)  # the frames done, whatever the bar last showed
        self.worker = None
        self.track_button.setEnabled(True)
        self.cancel_button.setEnabled(False)

    def add_layers(self, analysis: Analysis) -> None:
        """Show ``analysis`` as the tracked-marker Points and the Tracks layers.

        Called when a run returns, and by "Open project" for the analysis it restores.
        """
        stack = self.state.frame_ndim == 3
        points, features = marker_points(analysis, stack)
        colours = point_colours(features)
        size = 0.3 * analysis.first.pitch_px
        upsert_layer(
            self.viewer,
            TRACKED_LAYER,
            "points",
            points,
            ndim=points.shape[1],
            features=features,
            face_color=colours,
            size=size,
            border_width=0,
            metadata={ROLE_KEY: "markers"},
            refresh=("face_color",),
        )
        if not stack:
            return
        # One track per grid node, in (track_id, frame, row, col) order as Tracks wants;
        # through measured positions only, not the drawn gap positions.
        n_cols = analysis.grid_shape[1]
        measured = features["valid"].to_numpy().astype(bool)
        ids = features["grid_row"].to_numpy() * n_cols + features["grid_col"].to_numpy()
        tracks = np.column_stack([ids, points])[measured]
        tracks = tracks[np.lexsort((tracks[:, 1], tracks[:, 0]))]
        upsert_layer(
            self.viewer,
            TRACKS_LAYER,
            "tracks",
            tracks,
            tail_length=5,
            tail_width=1,
            visible=False,
            metadata={ROLE_KEY: "tracks"},
        )
