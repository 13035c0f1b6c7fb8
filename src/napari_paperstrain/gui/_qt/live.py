"""The frames step's "Live" toggle: follow the folder the camera writes into during the test.

Checked, it follows a folder (:class:`~napari_paperstrain.workflow.LiveFrames`) in a
``thread_worker`` running the one run sequence
(:func:`~napari_paperstrain.workflow.iter_run`), as ``paperstrain watch`` does: the
"Live frames" stack grows by each frame as it is tracked, the latest is shown with its
markers coloured by their local strain along y, and the status line gives the mean
strains and Poisson's ratio of that frame. Unchecked, the follower stops; the frames
complete by then are tracked and the run's result is kept (:attr:`LiveToggle.result`).
The window never waits on a file or a frame's tracking: only the drawing is done on the
GUI thread.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
from napari.qt.threading import thread_worker
from qtpy.QtWidgets import QCheckBox, QHBoxLayout, QLabel, QLineEdit, QVBoxLayout, QWidget

from napari_paperstrain.engine import Parameters, Tracks, measure
from napari_paperstrain.engine.geometry import find_grid
from napari_paperstrain.gui._qt._workers import wait_at_exit
from napari_paperstrain.gui._state import ROLE_KEY
from napari_paperstrain.workflow import LiveFrames, RunResult, iter_run

if TYPE_CHECKING:
    from napari_paperstrain.gui._qt.roi import RoiWidget

__all__ = ["LIVE_FRAMES", "LIVE_MARKERS", "LiveToggle", "add_live_toggle"]

LIVE_FRAMES = "Live frames"
LIVE_MARKERS = "Live markers"


def add_live_toggle(widget: RoiWidget) -> LiveToggle:
    """Add the "Live" toggle under the frames step's controls."""
    toggle = LiveToggle(widget.viewer, widget.state)
    widget.layout().addRow(toggle)
    return toggle


class LiveToggle(QWidget):
    """A "Live" check box and the folder it follows (see the module docstring).

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
        Its ROI corners and parameters are those of the run (no ROI: the grid is found on
        frame 0).
    """

    def __init__(self, viewer, state) -> None:
        super().__init__()
        self.viewer, self.state = viewer, state
        self.check = QCheckBox("Live")
        self.check.setToolTip("Follow the folder the camera writes into, frame by frame")
        self.folder = QLineEdit()
        self.folder.setPlaceholderText("folder the camera writes into")
        self.status = QLabel("")
        self.status.setWordWrap(True)
        row = QHBoxLayout()
        row.addWidget(self.check)
        row.addWidget(self.folder)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(row)
        layout.addWidget(self.status)
        self.frames: LiveFrames | None = None
        self.worker = None
        self.result: RunResult | None = None
        self.idle_timeout_s: float | None = None
        self._stack = np.zeros((0, 1, 1), np.float32)
        self._n = 0
        self.check.toggled.connect(self._toggled)

    def _toggled(self, on: bool) -> None:
        if on:
            self.start()
        elif self.frames is not None:
            self.frames.stop("unchecked")

    def start(self) -> None:
        """Follow :attr:`folder`'s text (the check box does it when checked)."""
        folder = self.folder.text().strip()
        if not folder:
            self.status.setText("Give the folder the camera writes into, then check Live.")
            self.check.setChecked(False)
            return
        self.result, self._n = None, 0
        self.frames = LiveFrames(folder, idle_timeout_s=self.idle_timeout_s)
        corners = None if self.state.corners is None else np.array(self.state.corners)
        self.worker = _follow(self.frames, corners, self.state.params)
        self.worker.yielded.connect(self._show)
        self.worker.returned.connect(self._finished)
        self.worker.errored.connect(self._failed)
        wait_at_exit()
        self.worker.start()
        self.status.setText(f"Waiting for frames in {folder} ...")

    def _show(self, item: tuple) -> None:
        i, frame, points, eps_y, sx, sy, nu = item
        if self._n == len(self._stack) or frame.shape != self._stack.shape[1:]:
            grown = np.zeros((max(16, 2 * len(self._stack)), *frame.shape), np.float32)
            grown[: self._n] = self._stack[: self._n]
            self._stack = grown
        self._stack[i] = frame
        self._n = i + 1
        data = self._stack[: self._n]  # a view: the stack grows without copies
        if LIVE_FRAMES in self.viewer.layers:
            self.viewer.layers[LIVE_FRAMES].data = data
        else:
            self.viewer.add_image(data, name=LIVE_FRAMES, metadata={ROLE_KEY: "live"})
        features = {"eps_y": eps_y}
        if LIVE_MARKERS in self.viewer.layers:
            layer = self.viewer.layers[LIVE_MARKERS]
            layer.data, layer.features = points, features
            layer.face_color = "eps_y"
        else:
            self.viewer.add_points(
                points, name=LIVE_MARKERS, size=6, features=features, face_color="eps_y",
                face_colormap="turbo", metadata={ROLE_KEY: "live"},
            )  # fmt: skip
        step = list(self.viewer.dims.current_step)
        step[0] = i
        self.viewer.dims.current_step = tuple(step)
        lag, lag_s = self.frames.lag() if self.frames is not None else (0, 0.0)
        behind = f"; {lag} frames behind ({lag_s:.1f} s)" if lag else ""
        self.status.setText(
            f"frame {i}: Sx {sx:+.6f}, Sy {sy:+.6f}, nu {nu:.4f}{behind}"
        )  # fmt: skip

    def _finished(self, run: RunResult) -> None:
        self.result = run
        n = run.analysis.n_frames
        last = run.analysis.strain.mean_y[-1]
        self.status.setText(f"Live stopped after {n} frames (last Sy {last:+.6f})")
        self.check.blockSignals(True)
        self.check.setChecked(False)
        self.check.blockSignals(False)

    def _failed(self, exc: BaseException) -> None:
        self.status.setText(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        self.check.blockSignals(True)
        self.check.setChecked(False)
        self.check.blockSignals(False)


@thread_worker
def _follow(frames: LiveFrames, corners: np.ndarray | None, params: Parameters):
    """The run over the growing folder; yields what to draw of each frame tracked."""
    try:
        if corners is None:  # no ROI picked: the largest complete grid of frame 0
            corners = find_grid(np.asarray(frames[0])).corners
        latest: dict[int, np.ndarray] = {}
        drawn: list[tuple] = []

        def keep(i: int, frame: np.ndarray) -> None:
            latest.clear()
            latest[i] = frame

        def line(tracks: Tracks) -> None:
            i = tracks.n_frames - 1
            pick = [0, i]
            arrays = (tracks.positions[pick], tracks.valid[pick], tracks.strength[pick])
            two = Tracks(tracks.first, tracks.params, *arrays, tracks.corrections)
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")  # a Poisson fit over two frames is no fit
                a = measure(two)
            ok = tracks.valid[i]
            points = np.column_stack([np.full(ok.sum(), i), tracks.positions[i][ok]])
            eps = a.strain.eps_y[1][ok]
            drawn.append((i, latest.get(i), points, np.nan_to_num(eps), a.strain.mean_x[1],
                          a.strain.mean_y[1], a.poisson[1]))  # fmt: skip

        gen = iter_run(frames, corners, params, on_frame=keep, on_tracked=line)
        while True:
            try:
                next(gen)
            except StopIteration as stop:
                return stop.value
            item = drawn.pop()
            if item[1] is not None:
                yield item
    finally:
        frames.close()
