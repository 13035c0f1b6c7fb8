"""Save and open projects: the whole analysis of one viewer in one file, as ``paperstrain run``
reads it.

"Save project" writes the frames (paths and fingerprints), ROI corners, parameters,
corrections and plate settings (reference plates, machine log) to the project file and,
when the analysis on screen was computed from exactly those (with the plates applied to
it, if any), its results to the ``<stem>.results`` folder beside it (as ``paperstrain run``
would, so a batch skips the project). "Open project" opens the frames, puts the corners,
parameters, corrections and plates back into the steps' widgets and, when the results
folder is current, shows its analysis again, with a machine log its sync and forces in
the machine plots (:mod:`.._rig_restore`); nothing is recomputed but the first frame's grid
and that sync. The worker functions are in :mod:`._project_io`.

Hashing the frames and reading the results take seconds on long RAW sequences, so both run
in a ``thread_worker``; the layers change only in its ``returned`` handler, on the GUI thread.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from napari.layers import Image, Points
from napari.qt.threading import FunctionWorker, thread_worker
from napari.utils.notifications import show_error, show_info, show_warning
from qtpy.QtCore import Signal
from qtpy.QtWidgets import QFileDialog, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from napari_paperstrain.engine import Parameters
from napari_paperstrain.gui._project_io import read_project, write_project
from napari_paperstrain.gui._reader import FRAME_PATHS_KEY
from napari_paperstrain.gui._state import AnalysisState, remove_result_layers, same_layer
from napari_paperstrain.gui._view import apply_view, capture_view
from napari_paperstrain.project import Project, rig_options
from napari_paperstrain.workflow import one_line

if TYPE_CHECKING:
    import napari

    from napari_paperstrain.engine import Analysis
    from napari_paperstrain.engine.rig import RigResult
    from napari_paperstrain.workflow import RigOptions

__all__ = ["ProjectWidget", "read_project", "write_project"]

_FILTER = "paperstrain project (*.json)"


class ProjectWidget(QWidget):
    """The "Save project" and "Open project" buttons, and the project's file.

    The other steps' widgets are reached only through the callables given, so this module
    knows nothing of how they show the state.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    select_image : callable
        ``select_image(layer)`` makes an image layer the analysed frames.
    roi_layer : callable
        ``roi_layer()`` returns the "ROI corners" Points layer (created if missing).
    show_parameters : callable
        ``show_parameters(params)`` puts parameters into the controls.
    refresh : callable
        ``refresh()`` brings the state up to date with the controls now (pending preview).
    show_tracked : callable
        ``show_tracked(analysis)`` draws the tracked-marker layers of an analysis.
    plate_options : callable, optional
        ``plate_options()`` returns the plate settings on screen (a RigOptions or None).
    show_plates : callable, optional
        ``show_plates(options)`` puts a project's plate settings (or None) on screen.
    """

    saved = Signal(object)  # the Project written
    opened = Signal(object)  # the Project opened
    failed = Signal(str)  # the one-line reason

    def __init__(
        self,
        viewer: napari.viewer.Viewer,
        state: AnalysisState,
        *,
        select_image: Callable[[Image], None],
        roi_layer: Callable[[], Points],
        show_parameters: Callable[[Parameters], None],
        refresh: Callable[[], None],
        show_tracked: Callable[[Analysis], None],
        plate_options: Callable[[], RigOptions | None] = lambda: None,
        show_plates: Callable[[RigOptions | None], None] = lambda options: None,
        local_node: Callable[[], tuple[int, int] | None] = lambda: None,
        show_local_node: Callable[[tuple[int, int]], None] = lambda node: None,
    ) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self._select_image = select_image
        self._roi_layer = roi_layer
        self._show_parameters = show_parameters
        self._refresh = refresh
        self._show_tracked = show_tracked
        self._plate_options = plate_options
        self._show_plates = show_plates
        self._local_node = local_node
        self._show_local_node = show_local_node
        self.project: Project | None = None
        self.worker: FunctionWorker | None = None
        self._why_not = ""  # why the last save left out the analysis on screen

        self.save_button = QPushButton("Save project...")
        self.save_button.setToolTip(
            "Frames, ROI, parameters and corrections to a file; the results beside it"
        )
        self.open_button = QPushButton("Open project...")
        self.status = QLabel("No project file: the analysis is not saved.")
        self.status.setWordWrap(True)
        row = QHBoxLayout()
        row.addWidget(self.save_button)
        row.addWidget(self.open_button)
        layout = QVBoxLayout(self)
        layout.addLayout(row)
        layout.addWidget(self.status)

        self.save_button.clicked.connect(self._ask_save)
        self.open_button.clicked.connect(self._ask_open)

    # -- save ------------------------------------------------------------------------
    def frame_paths(self) -> list[Path]:
        """The files of the analysed image layer, as the reader listed them.

        Raises
        ------
        ValueError
            No image layer, or one not read from frame files (sample data, an array).
        """
        layer = self.state.image_layer
        if layer is None:
            raise ValueError("open a frame sequence before saving a project")
        paths = layer.metadata.get(FRAME_PATHS_KEY)
        if not paths or len(paths) != len(self.state.frames()):
            raise ValueError(
                f"the frames of layer {layer.name!r} are not files read by this plugin (sample "
                "data or an array); open the folder of frames to save a project"
            )
        return [Path(p) for p in paths]

    def save_to(self, path: str | Path) -> FunctionWorker | None:
        """Save the analysis to project file ``path`` in a worker; emits :attr:`saved`.

        Returns
        -------
        FunctionWorker or None
            None if the analysis cannot be saved yet (the user is told why).
        """
        if self.worker is not None:
            return self.worker
        try:
            self._refresh()  # the parameters on screen, not those of a pending preview
        except ValueError as exc:  # invalid on screen: the state holds older ones
            self._fail(f"cannot save the project: {exc}")
            return None
        s = self.state
        try:
            frames = self.frame_paths()
            if s.corners is None:
                raise ValueError("click the 4 ROI corners before saving a project")
        except ValueError as exc:
            self._fail(str(exc))
            return None
        plates = self._plate_options()
        analysis, self._why_not = s.analysis, ""
        if s.analysis is None:
            self._why_not = "no results yet (track, then save again)"
        elif not s.analysis_is_current():
            self._why_not = "results not saved: the inputs changed since tracking (track again)"
        elif s.rig_options != plates:
            self._why_not = (
                "results not saved: the plate settings are not those applied to them "
                "(Apply to results, then save again)"
            )
        elif plates is not None and s.rig is None:  # opened from a project's results
            self._why_not = (
                "results not saved: the plates were opened, not applied here "
                "(track and apply again, or use paperstrain run)"
            )
        if self._why_not:
            analysis = None
        args = (Path(path).absolute(), frames, s.corners.copy(), s.params, s.corrections)
        args += (analysis, self.project, plates, s.rig if analysis is not None else None)
        args += (capture_view(self.viewer, s.image_layer, self._local_node()),)
        return self._start(write_project, args, self._on_saved, f"Saving {args[0]}...")

    def _on_saved(self, value: tuple[Project, Path | None]) -> None:
        project, results = value
        self.project = project
        where = f"; results in {results.name}" if results is not None else f"; {self._why_not}"
        self.status.setText(f"Project {project.path}{where}")
        show_info(f"paperstrain: saved project {project.path.name}{where}")
        self.saved.emit(project)

    # -- open ------------------------------------------------------------------------
    def open_from(self, path: str | Path) -> FunctionWorker | None:
        """Read project ``path`` in a worker, then :meth:`restore` it; emits :attr:`opened`."""
        if self.worker is not None:
            return self.worker
        path = Path(path).absolute()
        return self._start(read_project, (path,), self._on_read, f"Opening {path}...")

    def _on_read(
        self, value: tuple[Project, Analysis | None, RigResult | None, list[str]]
    ) -> None:
        project, analysis, rig, messages = value
        try:
            self.restore(project, analysis, rig)
        except (ValueError, OSError) as exc:
            self._fail(f"cannot open project {project.path.name}: {exc}")
            return
        for message in messages:
            show_warning(f"paperstrain: {message}")
        shown = "with its results" if analysis is not None else "without results (track them)"
        self.status.setText(f"Project {project.path} {shown}")
        self.opened.emit(project)

    def restore(
        self, project: Project, analysis: Analysis | None = None, rig: RigResult | None = None
    ) -> Image:
        """Show a project in the viewer: frames, corrections, parameters, ROI, results.

        Corrections and parameters go in before the corners, so that the first preview
        they trigger is already the saved grid. ``rig``: the sync and forces read back
        with ``analysis`` (:func:`~.._rig_restore.restore_rig`), shown by the plots.

        Returns
        -------
        napari.layers.Image
            The frames layer (an open one listing the same files is reused).
        """
        layer = self._frames_layer(project.frame_paths())
        self._select_image(layer)
        if not same_layer(self.state.image_layer, layer):
            raise ValueError(f"layer {layer.name!r} could not be chosen as the frames")
        self.state.set_corrections(project.corrections(), np.array(project.roi_corners))
        self._show_parameters(project.parameters())
        plates = rig_options(project)
        self._show_plates(plates)
        roi = self._roi_layer()
        corners = np.array(project.roi_corners)
        roi.data = corners if roi.ndim == 2 else np.column_stack([np.zeros(4), corners])
        self._refresh()  # the preview of frame 0: the grid layers of the corrections
        if analysis is None:
            self.state.set_analysis(None)
            remove_result_layers(self.viewer)
        else:
            # The analysis was computed from the file's parameters: if the controls show
            # them otherwise (rounded, or "auto" estimated), it is not current any more.
            self.state.begin_run(replace(self.state.inputs(), params=project.parameters()))
            self._show_tracked(analysis)
            if plates is not None and plates.applies():  # its results have the plates applied
                self.state.set_rig(analysis, None, plates, None, restored=rig)
            else:
                self.state.set_analysis(analysis)
        apply_view(self.viewer, project.view)
        if project.view is not None and project.view.local_node is not None:
            self._show_local_node(project.view.local_node)
        self.project = project
        return layer

    def _frames_layer(self, paths: list[Path]) -> Image:
        listed = [str(p) for p in paths]
        for layer in self.viewer.layers:
            if isinstance(layer, Image) and layer.metadata.get(FRAME_PATHS_KEY) == listed:
                return layer
        layers = self.viewer.open(listed, stack=True, plugin="napari-paperstrain")
        return layers[0]

    # -- running and reporting ---------------------------------------------------------
    def _start(
        self, func: Callable, args: tuple, on_done: Callable, message: str
    ) -> FunctionWorker:
        # "errored" given here also keeps napari from raising it again in the GUI thread:
        # the user gets the one-line notification, not a traceback dialog.
        connect = {
            "returned": on_done,
            "errored": lambda exc: self._fail(str(exc)),
            "finished": self._on_finished,
        }
        worker = thread_worker(func, start_thread=False, connect=connect)(*args)
        self.worker = worker
        self.save_button.setEnabled(False)
        self.open_button.setEnabled(False)
        self.status.setText(message)
        worker.start()
        return worker

    def _on_finished(self) -> None:
        self.worker = None
        self.save_button.setEnabled(True)
        self.open_button.setEnabled(True)

    def _fail(self, message: str) -> None:
        message = one_line(message) or "unknown error"
        self.status.setText(message)
        show_error(f"paperstrain: {message}")
        self.failed.emit(message)

    def _ask_save(self) -> None:
        start = str(self.project.path) if self.project and self.project.path else "project.json"
        path, _ = QFileDialog.getSaveFileName(self, "Save project", start, _FILTER)
        if path:
            self.save_to(path if Path(path).suffix else f"{path}.json")

    def _ask_open(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open project", "", _FILTER)
        if path:
            self.open_from(path)
