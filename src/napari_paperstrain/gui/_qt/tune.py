"""Step 2: the method's parameters, with a live preview of the dots and the grid.

Moving the threshold slider (or any other control) re-runs the detection on the ROI of
the current frame and the grid assignment of frame 0 after a short pause, so that the
user sees at once which dots a threshold keeps and which grid nodes stay empty.

The computation (:mod:`._preview`) runs in a napari ``thread_worker`` so that a large
frame never freezes the slider; at most one preview runs at a time, the latest request
waits for it, and a result that no longer answers the latest request is dropped.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from napari.qt.threading import FunctionWorker, thread_worker
from napari.utils.notifications import show_error
from qtpy.QtCore import Qt, QTimer
from qtpy.QtWidgets import (
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QSpinBox,
    QWidget,
)

from napari_paperstrain.engine import Parameters
from napari_paperstrain.gui._messages import in_gui_terms
from napari_paperstrain.gui._preview import (
    FrameCache,
    PreviewRequest,
    PreviewResult,
    compute_preview,
)
from napari_paperstrain.gui._state import (
    MAXIMA_LAYER,
    ROLE_KEY,
    AnalysisState,
    layer_key,
    upsert_layer,
)
from napari_paperstrain.project import CONTROL_DECIMALS

if TYPE_CHECKING:
    import napari

__all__ = ["TuneWidget"]

_SLIDER_STEPS = 1000
_DEBOUNCE_MS = 80  # coalesces a drag; the worker keeps the GUI free meanwhile


def _spin(lo: float, hi: float, decimals: int, step: float, auto: bool) -> QDoubleSpinBox:
    box = QDoubleSpinBox()
    box.setRange(lo, hi)
    box.setDecimals(decimals)
    box.setSingleStep(step)
    if auto:
        # The minimum reads "auto": the engine estimates the value from frame 0.
        box.setSpecialValueText("auto")
    return box


class TuneWidget(QWidget):
    """RES, pitch, dot size, threshold and strain base, with a debounced live preview.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self.last_preview_seconds = float("nan")
        self.n_maxima = 0
        self._first_key: tuple | None = None
        self._last_error = ""
        self._slider_max = 1.0  # threshold at the slider's end; set by the first estimate
        self._worker: FunctionWorker | None = None
        self._queued: PreviewRequest | None = None  # the next request, while one runs
        self._serial = 0  # of the latest request; older results are dropped
        self._frames = FrameCache()
        self._image = state.image_layer  # the frames the values on screen are of
        self._make_controls()
        self._lay_out()
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(_DEBOUNCE_MS)
        self._timer.timeout.connect(self.update_preview)
        self._connect()
        self.schedule_preview()  # the ROI may be known already (sample data, reopened widget)

    def _make_controls(self) -> None:
        # The decimals a project made on the command line is rounded to (`--estimate`).
        dec = CONTROL_DECIMALS
        self.res = _spin(0.0, 5000.0, dec["res_px_per_mm"], 0.1, auto=True)
        self.pitch = _spin(0.05, 100.0, dec["pitch_mm"], 0.1, auto=False)
        self.pitch.setValue(1.0)
        self.dot = _spin(0.0, 50.0, dec["dot_mm"], 0.01, auto=True)
        self.threshold = _spin(0.0, 1e6, dec["threshold"], 0.001, auto=True)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        # Position 0 would be threshold 0, which the spin box reads as "auto".
        self.slider.setRange(1, _SLIDER_STEPS)
        self.slider.setEnabled(False)
        self.base_m = QSpinBox()
        self.base_m.setRange(1, 20)
        self.base_m.setValue(2)
        self.fraction = _spin(0.0, 0.99, dec["min_strain_fraction"], 0.05, auto=False)
        self.fraction.setValue(0.3)
        self.estimate_button = QPushButton("Estimate from frame 0")
        self.status = QLabel("Set the ROI to preview the dots.")
        self.status.setWordWrap(True)

    def _lay_out(self) -> None:
        thr_row = QHBoxLayout()
        thr_row.addWidget(self.slider, 1)
        thr_row.addWidget(self.threshold)
        form = QFormLayout(self)
        form.addRow("RES (px/mm)", self.res)
        form.addRow("Pitch (mm)", self.pitch)
        form.addRow("Dot size (mm)", self.dot)
        form.addRow("Threshold", thr_row)
        form.addRow("Base m (pitches)", self.base_m)
        form.addRow("Fit: min |Sy| fraction", self.fraction)
        form.addRow(self.estimate_button)
        form.addRow(self.status)

    def _connect(self) -> None:
        """Any control, the ROI, the image, a correction or the frame shown: a new preview."""
        for box in (self.res, self.pitch, self.dot, self.threshold, self.fraction):
            box.valueChanged.connect(self.schedule_preview)
        self.base_m.valueChanged.connect(self.schedule_preview)
        self.threshold.valueChanged.connect(self._threshold_to_slider)
        self.slider.valueChanged.connect(self._slider_to_threshold)
        self.estimate_button.clicked.connect(self.estimate)
        self.state.corners_changed.connect(self.schedule_preview)
        self.state.image_changed.connect(self._on_image_changed)
        self.state.corrections_changed.connect(self.schedule_preview)
        self.viewer.dims.events.current_step.connect(self._on_step)

    def _on_step(self, event=None) -> None:
        """Another frame shown: its maxima, unless their layer is hidden.

        Hidden (as it is once results are shown), the maxima of every frame stepped
        through would cost a detection and a redraw each for nothing on screen; shown
        again, the layer gets the frame's maxima (its visible event).
        """
        layer = self.viewer.layers[MAXIMA_LAYER] if MAXIMA_LAYER in self.viewer.layers else None
        if layer is None or layer.visible:
            self.schedule_preview()

    # -- parameters ----------------------------------------------------------------
    def parameters(self) -> Parameters:
        """The controls as engine Parameters ("auto" is None: estimated by the engine).

        Fields this widget has no control for (camera geometry, lens) keep the shared
        state's values, so a preview or an opened project does not reset them.

        Raises
        ------
        ValueError
            The values on screen are not valid parameters (one line naming the control).
        """
        dot, pitch = self.dot.value(), self.pitch.value()
        if dot and dot >= pitch:
            # The one rule the spin boxes' ranges cannot hold; the engine's own message
            # would name its field and command-line flag, not the control on screen.
            raise ValueError(
                f"Dot size (mm) {dot:g} is not below Pitch (mm) {pitch:g}; set the printed "
                "dot diameter, or auto (0) to estimate it"
            )
        return replace(
            self.state.params,
            res_px_per_mm=self.res.value() or None,
            pitch_mm=self.pitch.value(),
            dot_mm=self.dot.value() or None,
            threshold=self.threshold.value() or None,
            base_m=self.base_m.value(),
            min_strain_fraction=self.fraction.value(),
        )

    def set_parameters(self, params: Parameters) -> None:
        """Show ``params`` in the controls (None shows "auto") and refresh the preview."""
        # Geometry and lens have no control here: they come from the state from now on.
        self.state.set_params(params)
        boxes = (self.res, self.pitch, self.dot, self.threshold, self.base_m, self.fraction)
        values = (
            params.res_px_per_mm,
            params.pitch_mm,
            params.dot_mm,
            params.threshold,
            params.base_m,
            params.min_strain_fraction,
        )
        for box, value in zip(boxes, values, strict=True):
            box.blockSignals(True)
            box.setValue(box.minimum() if value is None else value)
            box.blockSignals(False)
        if params.threshold:
            self._set_slider_range(params.threshold)
        self.schedule_preview()

    def _set_slider_range(self, threshold: float) -> None:
        # Three times the automatic threshold covers everything from "every ripple of the
        # paper is a dot" to "no dot at all".
        self._slider_max = 3.0 * threshold
        self.slider.setEnabled(True)
        self._threshold_to_slider(self.threshold.value())

    def _threshold_to_slider(self, value: float) -> None:
        if not self.slider.isEnabled():
            return
        self.slider.blockSignals(True)
        self.slider.setValue(round(_SLIDER_STEPS * min(value / self._slider_max, 1.0)))
        self.slider.blockSignals(False)

    def _slider_to_threshold(self, position: int) -> None:
        self.threshold.setValue(self._slider_max * position / _SLIDER_STEPS)

    def estimate(self) -> None:
        """Replace RES, dot size and threshold with the engine's estimates from frame 0.

        The estimate runs in the preview's worker; the controls show it when it is done.
        """
        if self.state.corners is None or self.state.image_layer is None:
            self._error("set the image and the 4 ROI corners before estimating parameters")
            return
        self._set_auto()
        self.update_preview()

    def frame0(self) -> np.ndarray:
        """The first frame of the chosen frames, from the preview's cache when it has it.

        Raises
        ------
        ValueError
            No frames are chosen.
        """
        layer = self.state.image_layer
        if layer is None:
            raise ValueError("no image layer chosen; open a frame sequence first")
        return self._frames.get(self.state.frames(), layer.data, 0)

    # -- preview ---------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """True while a preview is waiting for the debounce, running or queued."""
        return self._timer.isActive() or self._worker is not None or self._queued is not None

    def schedule_preview(self, *args) -> None:
        """Run :meth:`update_preview` once the controls have been still for a moment."""
        self._serial += 1  # an input changed: a preview running now is already stale
        self._timer.start()

    def flush(self) -> None:
        """Make the state hold the parameters on screen now (a pending preview starts).

        Track and Save project call it first, so that they use exactly the values shown,
        never those of a preview still waiting for the debounce.

        Raises
        ------
        ValueError
            The values on screen are not valid parameters (one line naming the control).
            The state then still holds older ones: the caller must refuse its action.
        """
        try:
            params = self.parameters()
        except ValueError as exc:
            # Said here at once (the debounced preview would say it later); the caller
            # notifies, naming what it refused, so the user is not told twice.
            self._timer.stop()
            self._invalid(str(exc), notify=False)
            raise
        if self._timer.isActive() or self.state.params != params:
            self.update_preview()

    def _on_image_changed(self, layer) -> None:
        self._first_key = None
        previous, self._image = self._image, layer
        if previous is not None and layer is not None:
            # Another sequence: another camera distance, print or exposure. The values of
            # the last one would put its dots where these have none.
            self._set_auto()
            self.status.setText("Other frames: RES, dot size and threshold are estimated anew.")
        self.schedule_preview()

    def _set_auto(self) -> None:
        """RES, dot size and threshold to "auto": the next preview estimates them."""
        for box in (self.res, self.dot, self.threshold):
            box.blockSignals(True)
            box.setValue(box.minimum())
            box.blockSignals(False)
        self.slider.setEnabled(False)

    def update_preview(self) -> None:
        """Preview the dots of the current frame's ROI and the frame-0 grid, in a worker.

        Only the latest request counts: one made while a preview runs waits for it (a
        newer one replaces it), and the result of a request that is no longer the latest
        is dropped. Layers change in the worker's ``returned`` callback, on this thread.
        """
        self._timer.stop()
        try:
            params = self.parameters()
        except ValueError as exc:
            self._invalid(str(exc))
            return
        self.state.set_params(params)
        corners = self.state.corners
        if corners is None or self.state.image_layer is None:
            self._serial += 1  # whatever is running now answers an outdated question
            self._clear_maxima()
            self.status.setText("Set the ROI to preview the dots.")
            self._last_error = ""
            return
        layer = self.state.image_layer
        key = (params, corners.tobytes(), self.state.corrections, layer_key(layer))
        self._serial += 1
        request = PreviewRequest(
            serial=self._serial,
            frames=self.state.frames(),
            source=layer.data,
            index=self.state.current_frame(),
            corners=np.array(corners, float),
            params=params,
            corrections=self.state.corrections,
            grid_key=None if key == self._first_key else key,
        )
        if self._worker is None:
            self._start(request)
        else:
            self._queued = request

    def _start(self, request: PreviewRequest) -> None:
        connect = {
            "returned": self._on_result,
            "errored": self._on_errored,
            "finished": self._on_finished,
        }
        worker = thread_worker(compute_preview, start_thread=False, connect=connect)(
            request, self._frames
        )
        self._worker = worker
        worker.start()

    def _on_finished(self) -> None:
        self._worker = None
        if self._queued is not None:
            request, self._queued = self._queued, None
            self._start(request)

    def _on_errored(self, exc: Exception) -> None:
        # Not an engine ValueError (those come back in the result): a bug or an I/O error.
        self._error(f"Preview failed: {' '.join(str(exc).split()) or type(exc).__name__}")

    def _on_result(self, result: PreviewResult) -> None:
        request = result.request
        if request.serial != self._serial:
            return  # the controls, ROI or frame changed meanwhile: a newer request follows
        if result.estimated is not None:
            self.set_parameters(result.estimated)  # previews again with the values shown
            return
        if result.maxima is not None:
            self._show_maxima(result.maxima, request)
        if result.unreadable:
            # The reader warned, naming the file, when napari showed the frame blank: a
            # second toast would say it again. The grid of frame 0 still stands.
            self.status.setText(in_gui_terms(result.error))
            return
        if result.error:
            self._first_key = None
            self.state.set_first(None)
            self._error(result.error)
            return
        self.last_preview_seconds = result.seconds
        self._last_error = ""
        if result.first is not None:
            self._first_key = request.grid_key
            self.state.set_first(result.first)
        first = self.state.first
        grid = ""
        if first is not None:
            valid = first.assignment.valid
            grid = f"; grid {valid.shape[0]} x {valid.shape[1]} dots, {int((~valid).sum())} empty"
        self.status.setText(
            f"{self.n_maxima} maxima in the ROI{grid} ({1e3 * self.last_preview_seconds:.0f} ms)"
        )

    def _show_maxima(self, maxima: np.ndarray, request: PreviewRequest) -> None:
        self.n_maxima = len(maxima)
        ndim = self.state.frame_ndim
        if ndim == 3:
            maxima = np.column_stack([np.full(len(maxima), request.index), maxima])
        layer = upsert_layer(
            self.viewer,
            MAXIMA_LAYER,
            "points",
            maxima.reshape(-1, ndim),
            ndim=ndim,
            size=0.3 * request.params.res_px_per_mm * request.params.pitch_mm,
            symbol="cross",
            face_color="cyan",
            border_width=0,
            opacity=0.8,
            metadata={ROLE_KEY: "preview"},
        )
        layer.events.visible.connect(self._on_step)  # once: napari ignores repeats

    def _clear_maxima(self) -> None:
        if MAXIMA_LAYER in self.viewer.layers:
            layer = self.viewer.layers[MAXIMA_LAYER]
            layer.data = np.empty((0, layer.ndim))
        self.n_maxima = 0
        self._first_key = None
        self.state.set_first(None)

    def _invalid(self, message: str, notify: bool = True) -> None:
        """The controls hold no valid parameters: no preview, as none would be of them."""
        self._serial += 1  # a preview running now is of other values: drop its result
        self._clear_maxima()
        if notify:
            self._error(message)
        else:
            self._last_error = in_gui_terms(message)  # as _error keeps it: not said twice
            self.status.setText(self._last_error)

    def _error(self, message: str) -> None:
        message = in_gui_terms(message)
        self.status.setText(message)
        if message != self._last_error:
            # The slider fires many previews: notify each distinct problem once.
            show_error(message)
            self._last_error = message
