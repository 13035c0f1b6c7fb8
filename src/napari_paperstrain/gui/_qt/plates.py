"""Reference plates and the testing machine in napari (paper section 2.5).

One Shapes rectangle per plate ("Fixed plate" on the still jaw, "Moving plate" on the
moving jaw), drawn over frame 0. "Find corners" shows each plate's chessboard corners on
the current frame; "Apply to results" tracks the plates through the sequence in a worker
thread, removes the camera's motion from the tracked markers (the analysis is replaced by
the compensated one, so the strain maps and plots follow) and, with a machine log,
synchronises it and keeps the force per frame in :attr:`PlatesWidget.rig`.

The controls' settings are a :class:`~.._rig_options.RigOptions` (:meth:`PlatesWidget.options`),
applied by the function ``paperstrain analyze`` and ``run`` use, so that a project saved
here reruns headless to the same results; :meth:`PlatesWidget.show_options` puts a
project's settings back.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from napari.qt.threading import FunctionWorker, thread_worker
from napari.utils.notifications import show_error, show_info
from qtpy.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from napari_paperstrain.engine import PlateError
from napari_paperstrain.engine.detect import find_chessboard_corners
from napari_paperstrain.engine.rig import RigResult
from napari_paperstrain.gui._reader import FRAME_PATHS_KEY
from napari_paperstrain.gui._state import ROLE_KEY, AnalysisState, axis_labels, upsert_layer
from napari_paperstrain.workflow import RigOptions, apply_rig

if TYPE_CHECKING:
    import napari

__all__ = ["CORNERS_LAYER", "FIXED_LAYER", "MOVING_LAYER", "PlatesWidget"]

FIXED_LAYER = "Fixed plate"
MOVING_LAYER = "Moving plate"
CORNERS_LAYER = "Plate corners"
_COLOURS = {FIXED_LAYER: "cyan", MOVING_LAYER: "magenta"}


def _shown(region) -> np.ndarray:
    """A region's four vertices as a Shapes layer holds them (float32; a box's corners in
    the order of :func:`~..engine.rig.find_chessboard_corners`)."""
    v = np.asarray(region, dtype=float)
    if v.shape == (4,):
        v = v[[0, 1, 0, 3, 2, 3, 2, 1]].reshape(4, 2)
    return v.astype(np.float32)


def _spin(lo: float, hi: float, decimals: int, special: str) -> QDoubleSpinBox:
    box = QDoubleSpinBox()
    box.setRange(lo, hi)
    box.setDecimals(decimals)
    box.setSpecialValueText(special)  # shown at the minimum: "not given"
    return box


class PlatesWidget(QWidget):
    """Plate regions, their corners, camera-motion compensation and the machine log.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
        Shared with the other steps; :meth:`apply` replaces its analysis.
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer, self.state = viewer, state
        self.rig: RigResult | None = None
        self.worker: FunctionWorker | None = None
        #: The options last opened from a project: those the controls do not show (plate
        #: square, log columns, time shift, clamp length) are kept from them.
        self._opened = RigOptions()
        self.rows, self.cols = QSpinBox(), QSpinBox()
        for box in (self.rows, self.cols):
            box.setRange(1, 99)
            box.setSpecialValueText("auto")  # 1: the largest board in the region
        self.motion = QComboBox()
        self.motion.addItems(["rigid", "similarity", "affine"])
        self.log_path = QLineEdit()
        self.log_path.setPlaceholderText("testing-machine export (optional)")
        browse = QPushButton("...")
        self.interval = _spin(0.0, 3600.0, 3, "EXIF times")
        self.width_mm = _spin(0.0, 1000.0, 2, "log header")
        self.thickness_mm = _spin(0.0, 100.0, 3, "log header")
        self.regions_button = QPushButton("Draw plate regions")
        self.find_button = QPushButton("Find corners")
        self.apply_button = QPushButton("Apply to results")
        self.status = QLabel("Draw a rectangle over each plate in frame 0.")
        self.status.setWordWrap(True)

        form = QFormLayout()
        pattern = QHBoxLayout()
        pattern.addWidget(self.rows)
        pattern.addWidget(QLabel("x"))
        pattern.addWidget(self.cols)
        form.addRow("Inner corners", pattern)
        form.addRow("Camera motion", self.motion)
        log_row = QHBoxLayout()
        log_row.addWidget(self.log_path)
        log_row.addWidget(browse)
        form.addRow("Machine log", log_row)
        form.addRow("Frame interval (s)", self.interval)
        form.addRow("Width (mm)", self.width_mm)
        form.addRow("Thickness (mm)", self.thickness_mm)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.regions_button)
        layout.addLayout(form)
        buttons = QHBoxLayout()
        buttons.addWidget(self.find_button)
        buttons.addWidget(self.apply_button)
        layout.addLayout(buttons)
        layout.addWidget(self.status)

        browse.clicked.connect(self._browse)
        self.regions_button.clicked.connect(self.add_regions)
        self.find_button.clicked.connect(self.find_corners)
        self.apply_button.clicked.connect(self.apply)

    def _browse(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Testing-machine export")
        if path:
            self.log_path.setText(path)

    def pattern(self) -> tuple[int, int] | None:
        """The chessboard's inner corners (rows, cols), or None for "auto"."""
        r, c = self.rows.value(), self.cols.value()
        return None if r < 2 or c < 2 else (r, c)

    def add_regions(self) -> None:
        """Add a rectangle per plate (top quarter: moving, bottom quarter: fixed) to edit."""
        if self.state.image_layer is None:
            show_error("choose the frames first (step 1)")
            return
        m, n = self.state.image_layer.data.shape[-2:]
        boxes = {
            MOVING_LAYER: (0.03 * m, 0.25 * n, 0.2 * m, 0.75 * n),
            FIXED_LAYER: (0.8 * m, 0.25 * n, 0.97 * m, 0.75 * n),
        }
        for name, (r0, c0, r1, c1) in boxes.items():
            if name in self.viewer.layers:
                continue
            rect = np.array([[r0, c0], [r0, c1], [r1, c1], [r1, c0]])
            colour = _COLOURS[name]
            self.viewer.add_shapes(
                [rect],
                shape_type="rectangle",
                name=name,
                edge_width=3,
                edge_color=colour,
                face_color="transparent",
                metadata={ROLE_KEY: "plate"},
                axis_labels=axis_labels(2),
            )
        self.viewer.layers.selection.active = self.viewer.layers[MOVING_LAYER]
        self.viewer.layers[MOVING_LAYER].mode = "select"
        self.status.setText("Move and resize the two rectangles over the plates.")

    def regions(self) -> dict[str, np.ndarray | None]:
        """Each plate's region as (4, 2) (row, col) vertices, None where not drawn."""
        out: dict[str, np.ndarray | None] = {}
        for name in (FIXED_LAYER, MOVING_LAYER):
            layer = self.viewer.layers[name] if name in self.viewer.layers else None
            data = [] if layer is None else layer.data
            out[name] = np.asarray(data[-1])[:, -2:] if len(data) else None
        return out

    def find_corners(self) -> dict[str, np.ndarray]:
        """Find each drawn plate's corners on the current frame and show them."""
        if self.state.image_layer is None:
            show_error("choose the frames first (step 1)")
            return {}
        f = self.state.current_frame()
        frame = self.state.frames()[f]
        found, lines, points = {}, [], []
        for name, region in self.regions().items():
            if region is None:
                continue
            try:
                corners = find_chessboard_corners(frame, region, self.pattern())
            except PlateError as exc:
                lines.append(f"{name}: {exc}")
                continue
            found[name] = corners
            lines.append(f"{name}: {corners.shape[0]} x {corners.shape[1]} inner corners")
            points.append(corners.reshape(-1, 2))
        if not lines:
            show_error("draw the plate regions first (Draw plate regions)")
            return {}
        pts = np.concatenate(points) if points else np.zeros((0, 2))
        if self.state.frame_ndim == 3:
            pts = np.column_stack([np.full(len(pts), f), pts])
        upsert_layer(
            self.viewer,
            CORNERS_LAYER,
            "points",
            pts,
            size=6,
            face_color="yellow",
            metadata={ROLE_KEY: "plate_corners"},
        )
        self.status.setText("; ".join(lines))
        return found

    def options(self) -> RigOptions | None:
        """The settings on screen, or None when they change nothing (no plate, log or
        frame interval: see :meth:`~.._rig_options.RigOptions.applies`)."""
        shown, regions = {}, self.regions()
        for key, name in (("fixed_region", FIXED_LAYER), ("moving_region", MOVING_LAYER)):
            region, opened = regions[name], getattr(self._opened, key)
            if (
                region is not None
                and opened is not None
                and np.array_equal(region, _shown(opened))
            ):
                shown[key] = opened  # as opened: a box stays a box, and exact
            elif region is not None:
                shown[key] = tuple(tuple(float(v) for v in vertex) for vertex in region)
            else:
                shown[key] = None
        log = self.log_path.text().strip()
        options = replace(
            self._opened,
            **shown,
            pattern=self.pattern(),
            motion=self.motion.currentText(),
            log_path=Path(log) if log else None,
            frame_interval_s=self.interval.value() or None,
            width_mm=self.width_mm.value() or None,
            thickness_mm=self.thickness_mm.value() or None,
        )
        return options if options.applies() else None

    def show_options(self, options: RigOptions | None) -> None:
        """Put a project's plate settings into the controls and the plate rectangles.

        None removes the plate layers and resets the controls.
        """
        self._opened = options or RigOptions()
        self.rig = None  # of the analysis before: an opened project has its own results
        o = self._opened
        for name, region in ((FIXED_LAYER, o.fixed_region), (MOVING_LAYER, o.moving_region)):
            if region is None:
                if name in self.viewer.layers:
                    self.viewer.layers.remove(name)
                continue
            upsert_layer(
                self.viewer,
                name,
                "shapes",
                [_shown(region)],
                shape_type="rectangle",
                edge_width=3,
                edge_color=_COLOURS[name],
                face_color="transparent",
                metadata={ROLE_KEY: "plate"},
                axis_labels=axis_labels(2),
            )
        self.rows.setValue(o.pattern[0] if o.pattern else 1)
        self.cols.setValue(o.pattern[1] if o.pattern else 1)
        self.motion.setCurrentText(o.motion)
        self.log_path.setText("" if o.log_path is None else str(o.log_path))
        self.interval.setValue(o.frame_interval_s or 0.0)
        self.width_mm.setValue(o.width_mm or 0.0)
        self.thickness_mm.setValue(o.thickness_mm or 0.0)
        if options is not None:
            self.status.setText("Plate settings opened from the project.")

    def apply(self) -> FunctionWorker | None:
        """Track the plates, compensate the tracked markers and sync the log, in a worker."""
        if self.worker is not None:
            return self.worker
        state = self.state
        # To the markers as tracked: compensating an already compensated analysis would
        # remove the camera's motion twice.
        if state.tracked is None or not state.analysis_is_current():
            show_error("track the sequence first (step 4): plates are applied to its markers")
            return None
        options = self.options()
        if options is None or (options.fixed_region is None and options.moving_region is None):
            show_error("draw at least one plate region (Draw plate regions)")
            return None
        frames, tracked, run_inputs = state.frames(), state.tracked, state.analysis_inputs
        paths = state.image_layer.metadata.get(FRAME_PATHS_KEY)

        # Plates followed during the tracking, if they are these: no second read.
        passed = state.plate_pass
        followed = None if passed is None else passed.for_run(options, tracked)

        def work() -> RigResult:
            return apply_rig(frames, tracked.tracks, options, paths, followed)[1]

        def done(rig: RigResult) -> None:
            self.rig = rig
            state.begin_run(run_inputs)  # same inputs: the results stay current
            state.set_rig(rig.analysis, rig, options, tracked)
            self.status.setText(self._summary(rig))
            show_info(f"paperstrain: {self._summary(rig)}")

        def failed(exc: Exception) -> None:
            message = " ".join(str(exc).split()) or type(exc).__name__
            self.status.setText(f"Plates failed: {message}")
            show_error(f"Plates failed: {message}")

        def finished() -> None:
            self.worker = None
            self.apply_button.setEnabled(True)

        connect = {"returned": done, "errored": failed, "finished": finished}
        self.worker = thread_worker(work, start_thread=False, connect=connect)()
        self.apply_button.setEnabled(False)
        self.status.setText("Tracking the plates...")
        self.worker.start()
        return self.worker

    @staticmethod
    def _summary(rig: RigResult) -> str:
        parts = []
        if rig.fixed is not None:
            parts.append(
                f"camera motion removed ({int(rig.fixed.valid.all(axis=(1, 2)).sum())}"
                f" of {len(rig.fixed.valid)} frames with the whole fixed plate)"
            )
        if rig.jaw_mm is not None:
            parts.append(f"jaw travel {np.nanmax(np.abs(rig.jaw_mm)):.3f} mm")
        if rig.sync is not None:
            parts.append(f"dt = {rig.sync.dt:+.3f} s +- {rig.sync.dt_uncertainty:.3f} s")
        if rig.tensile is not None:
            parts.append(f"tensile strength {rig.tensile.tensile_strength_kn_m:.4g} kN/m")
        return "; ".join(parts)
