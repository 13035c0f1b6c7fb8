"""The "Paper strain analysis" dock widget: the steps of the method, top to bottom."""

from __future__ import annotations

from typing import TYPE_CHECKING

from napari.utils.notifications import show_error
from qtpy.QtWidgets import QGroupBox, QPushButton, QScrollArea, QVBoxLayout, QWidget

from napari_paperstrain.gui._qt._workers import wait_at_exit
from napari_paperstrain.gui._qt.correct import CorrectWidget
from napari_paperstrain.gui._qt.geometry import GeometryWidget
from napari_paperstrain.gui._qt.machine_plots import MachinePlotsWidget
from napari_paperstrain.gui._qt.plates import PlatesWidget
from napari_paperstrain.gui._qt.plots import PlotsWidget
from napari_paperstrain.gui._qt.project import ProjectWidget
from napari_paperstrain.gui._qt.results import ResultsWidget
from napari_paperstrain.gui._qt.roi import RoiWidget
from napari_paperstrain.gui._qt.track import TrackWidget
from napari_paperstrain.gui._qt.tune import TuneWidget
from napari_paperstrain.gui._state import AnalysisState

if TYPE_CHECKING:
    import napari

__all__ = ["PaperStrainWidget"]


def _group(title: str, widget: QWidget) -> QGroupBox:
    box = QGroupBox(title)
    layout = QVBoxLayout(box)
    layout.setContentsMargins(4, 4, 4, 4)
    layout.addWidget(widget)
    return box


class PaperStrainWidget(QScrollArea):
    """ROI, parameters, corrections, tracking and results of one analysis, in one dock.

    The plots go into a dock of their own at the bottom of the window (wide plots do not
    fit the side panel); it opens with the first results or with "Show plots".

    Parameters
    ----------
    viewer : napari.viewer.Viewer
        Injected by napari.
    """

    def __init__(self, viewer: napari.viewer.Viewer) -> None:
        super().__init__()
        wait_at_exit()  # quitting napari while a worker runs must not abort the process
        self.viewer = viewer
        self.state = AnalysisState(viewer)
        self.roi = RoiWidget(viewer, self.state)
        self.tune = TuneWidget(viewer, self.state)
        self.camera_geometry = GeometryWidget(viewer, self.state)
        self.correct = CorrectWidget(viewer, self.state, frame0=self.tune.frame0)
        self.track = TrackWidget(
            viewer,
            self.state,
            before_start=self._before_track,
            plate_options=lambda: self.plates.options(),
        )
        self.plots = PlotsWidget(viewer, self.state)
        self.results = ResultsWidget(viewer, self.state, save_figure=self.plots.save)
        self.plates = PlatesWidget(viewer, self.state)
        self.machine_plots = MachinePlotsWidget(viewer, self.state)
        self.project = ProjectWidget(
            viewer,
            self.state,
            select_image=lambda layer: self.roi.image_combo.setCurrentText(layer.name),
            roi_layer=self.roi.roi_layer,
            show_parameters=self.tune.set_parameters,
            refresh=self.tune.flush,
            show_tracked=self.track.add_layers,
            plate_options=self.plates.options,
            show_plates=self.plates.show_options,
            local_node=self._local_node,
            show_local_node=lambda node: self.machine_plots.local.set_node(*node),
        )
        self._plots_docked = False
        self.plots_button = QPushButton("Show plots")

        body = QWidget()
        layout = QVBoxLayout(body)
        layout.addWidget(_group("Project", self.project))
        layout.addWidget(_group("1. Frames and ROI corners", self.roi))
        layout.addWidget(_group("2. Parameters (live preview)", self.tune))
        layout.addWidget(_group("Camera geometry and grid quality", self.camera_geometry))
        layout.addWidget(_group("3. Correct the frame-0 grid", self.correct))
        layout.addWidget(_group("4. Track", self.track))
        layout.addWidget(_group("5. Results", self.results))
        layout.addWidget(_group("6. Reference plates and testing machine", self.plates))
        layout.addWidget(self.plots_button)
        layout.addStretch(1)
        self.setWidget(body)
        self.setWidgetResizable(True)
        self.setMinimumWidth(340)

        self.plots_button.clicked.connect(self.show_plots)
        state = self.state
        for signal in (
            state.params_changed,
            state.corners_changed,
            state.corrections_changed,
            state.image_changed,
            state.analysis_changed,
        ):
            signal.connect(self._mark_stale)
        self.state.analysis_changed.connect(lambda a: a is not None and self.show_plots())
        # Plates applied (or opened): the sync and force plots, beside the strain plots.
        self.state.analysis_changed.connect(
            lambda a: self.state.shown_rig is not None and self.machine_plots.dock()
        )

    def _mark_stale(self, *args) -> None:
        """Results whose inputs changed are marked out of date in the box and the plots."""
        self.plots.mark_stale(self.results.refresh_staleness().message())

    def _local_node(self) -> tuple[int, int] | None:
        choice = self.machine_plots.local.choice()
        return None if choice is None else choice.first

    def _before_track(self) -> bool:
        """Bring the state to the parameters on screen; False refuses the run (told why)."""
        try:
            self.tune.flush()  # a pending preview: the parameters on screen
        except ValueError as exc:
            # Tracking now would use the older parameters the state still holds.
            message = f"cannot track: {exc}"
            self.track.status.setText(message)
            show_error(message)
            return False
        self.state.begin_run()  # what the results will be of, for "Save project"
        return True

    def show_plots(self) -> None:
        """Dock the plots at the bottom of the viewer window (once)."""
        if self._plots_docked:
            self.plots.show()
            return
        window = getattr(self.viewer, "window", None)
        if window is None:  # a headless ViewerModel: nothing to dock into
            return
        window.add_dock_widget(self.plots, name="Strain plots", area="bottom")
        self._plots_docked = True
