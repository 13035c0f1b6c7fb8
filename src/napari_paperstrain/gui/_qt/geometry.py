"""Step 2b: the camera geometry (one scale or the grid homography, lens on or off).

The choice goes into the shared :class:`~._state.AnalysisState`'s ``Parameters``
(``geometry``, ``lens_distortion``); below it, a read-only quality report of the current
frame-0 grid (:func:`~..engine.geometry.grid_quality`): the grid fit's residual, the tilt
of the optical axis, the lens shift at the image corner and the warnings, computed in a
``thread_worker`` whenever the grid or the parameters change.

The parameters step (:class:`~.tune.TuneWidget`) publishes ``Parameters`` built from its
own controls only, which leaves the geometry fields at their defaults. This widget puts
its choice back whenever that happens, and shows a geometry that anything else sets
(a project being opened, for instance).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from napari.qt.threading import FunctionWorker, thread_worker
from qtpy.QtCore import Qt
from qtpy.QtWidgets import QCheckBox, QComboBox, QFormLayout, QLabel, QWidget

from napari_paperstrain.engine import GEOMETRIES, Parameters
from napari_paperstrain.engine.geometry import grid_quality
from napari_paperstrain.gui._messages import geometry_in_gui_terms
from napari_paperstrain.gui._state import AnalysisState

if TYPE_CHECKING:
    import napari

    from napari_paperstrain.engine import FirstFrame

__all__ = ["GeometryWidget", "format_report"]

_LABELS = {
    "scale": "One scale (camera along the sample normal)",
    "projective": "Grid homography (tilted camera)",
}
_DEFAULT = (Parameters().geometry, Parameters().lens_distortion, None)
NO_GRID_TEXT = "Quality of the frame-0 grid: set the ROI to see it."


def _geometry_fields(params: Parameters) -> tuple:
    return params.geometry, params.lens_distortion, params.lens_coefficients


def format_report(report: dict, params: Parameters) -> str:
    """The quality report as a few lines of text for the panel.

    Parameters
    ----------
    report : dict
        From :func:`~..engine.geometry.grid_quality`.
    params : Parameters
        The geometry it was computed for (says what the residual is after).
    """
    after = "homography"
    if params.geometry == "projective" and (params.lens_distortion or params.lens_coefficients):
        after = "homography and lens"
    tilt = report["tilt_deg"]
    focal = "estimated" if report["focal_estimated"] else "assumed"
    lens = "estimated, not corrected" if report["distortion_estimated"] else "corrected"
    lines = [
        f"Grid fit residual ({after}): {report['residual_px']:.3f} px RMS, "
        f"max {report['residual_max_px']:.3f} px",
        f"Tilt: {tilt['total']:.1f} deg (about x {tilt['about_x']:+.1f}, about y "
        f"{tilt['about_y']:+.1f}; focal length {report['focal_px']:.0f} px, {focal})",
        f"Lens shift at the image corner: {report['distortion_px']:.2f} px ({lens})",
        f"Pitch uniformity in the plane: {report['pitch_uniformity']:.2%}; "
        f"missing dots: {report['missing_nodes']}",
    ]
    warnings = report["warnings"]
    lines.append("Warnings:" if warnings else "No warnings.")
    lines += [f"- {geometry_in_gui_terms(w)}" for w in warnings]
    return "\n".join(lines)


@dataclass(frozen=True)
class _Request:
    serial: int
    grid: np.ndarray
    params: Parameters
    shape: tuple[int, int] | None


def _compute(request: _Request) -> tuple[_Request, str]:
    """The report text, or why there is none (an engine ValueError is not a crash)."""
    try:
        report = grid_quality(request.grid, request.params, request.shape)
    except ValueError as exc:
        return request, f"No quality report: {exc}"
    return request, format_report(report, request.params)


class GeometryWidget(QWidget):
    """Geometry choice, lens correction on or off, and the frame-0 grid's quality.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self._worker: FunctionWorker | None = None
        self._queued: _Request | None = None
        self._serial = 0  # of the latest request; older reports are dropped
        self._calibrated: tuple[float, ...] | None = None  # a lens given with the params

        self.geometry_combo = QComboBox()
        for name in GEOMETRIES:
            self.geometry_combo.addItem(_LABELS.get(name, name), name)
        self.lens_check = QCheckBox("Correct lens distortion (fitted on frame 0)")
        self.lens_check.setToolTip(
            "Radial and tangential lens terms fitted jointly with the homography; the "
            "marker coordinates are corrected, never the image"
        )
        self.report = QLabel(NO_GRID_TEXT)
        self.report.setWordWrap(True)
        self.report.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        form = QFormLayout(self)
        form.addRow("Geometry", self.geometry_combo)
        form.addRow(self.lens_check)
        form.addRow(self.report)

        self.geometry_combo.currentIndexChanged.connect(self._on_control)
        self.lens_check.toggled.connect(self._on_control)
        state.params_changed.connect(self._on_params_changed)
        state.first_changed.connect(self._on_first_changed)
        self.show_parameters(state.params)
        self.update_report()

    # -- parameters ----------------------------------------------------------------
    def chosen(self, params: Parameters) -> Parameters:
        """``params`` with this widget's geometry and lens choice.

        A calibrated lens (``lens_coefficients``, e.g. from a project) that was shown
        here is kept while the geometry stays projective and the lens is not fitted on
        frame 0.
        """
        geometry = self.geometry_combo.currentData()
        projective = geometry == "projective"
        fit = projective and self.lens_check.isChecked()
        keep = self._calibrated if projective and not fit else None
        return replace(params, geometry=geometry, lens_distortion=fit, lens_coefficients=keep)

    def show_parameters(self, params: Parameters) -> None:
        """Show ``params``' geometry in the controls (without publishing anything)."""
        self._calibrated = params.lens_coefficients
        for control in (self.geometry_combo, self.lens_check):
            control.blockSignals(True)
        self.geometry_combo.setCurrentIndex(max(self.geometry_combo.findData(params.geometry), 0))
        self.lens_check.setChecked(params.lens_distortion)
        self.lens_check.setEnabled(params.geometry == "projective")
        for control in (self.geometry_combo, self.lens_check):
            control.blockSignals(False)

    def _on_control(self, *args) -> None:
        self.lens_check.setEnabled(self.geometry_combo.currentData() == "projective")
        self.state.set_params(self.chosen(self.state.params))  # the report follows

    def _on_params_changed(self, params: Parameters) -> None:
        wanted = self.chosen(params)
        if wanted != params:
            if _geometry_fields(params) != _DEFAULT:
                self.show_parameters(params)  # chosen elsewhere (a project): show it
            else:
                # The parameters step's own Parameters reset the geometry: put it back.
                self.state.set_params(wanted)
                return  # that emits params_changed again, which updates the report
        self.update_report()

    # -- quality report ----------------------------------------------------------------
    def _on_first_changed(self, first: FirstFrame | None) -> None:
        self.update_report()

    @property
    def busy(self) -> bool:
        """True while a report is being computed or waits for one to finish."""
        return self._worker is not None or self._queued is not None

    def update_report(self) -> None:
        """Recompute the report of the current frame-0 grid and parameters, in a worker."""
        self._serial += 1
        first = self.state.first
        if first is None:
            self._queued = None
            self.report.setText(NO_GRID_TEXT)
            return
        grid = np.where(first.assignment.valid[..., None], first.assignment.positions, np.nan)
        request = _Request(self._serial, grid, self.state.params, first.image_shape)
        if self._worker is None:
            self._start(request)
        else:
            self._queued = request  # only the latest waiting request counts

    def _start(self, request: _Request) -> None:
        connect = {"returned": self._on_result, "finished": self._on_finished}
        worker = thread_worker(_compute, start_thread=False, connect=connect)(request)
        self._worker = worker
        worker.start()

    def _on_finished(self) -> None:
        self._worker = None
        if self._queued is not None:
            request, self._queued = self._queued, None
            self._start(request)

    def _on_result(self, result: tuple[_Request, str]) -> None:
        request, text = result
        if request.serial == self._serial:
            self.report.setText(text)
