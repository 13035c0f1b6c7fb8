"""Step 1: choose the frames and click the four corner dots of the grid (the ROI)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from magicgui import magicgui
from napari.layers import Image, Points
from napari.utils.notifications import show_error
from qtpy.QtCore import QTimer
from qtpy.QtWidgets import QComboBox, QFormLayout, QHBoxLayout, QLabel, QPushButton, QWidget

from napari_paperstrain.engine.detect import corner_outside
from napari_paperstrain.engine.grid import order_corners
from napari_paperstrain.gui._qt.live import add_live_toggle
from napari_paperstrain.gui._qt.propose import add_propose_button
from napari_paperstrain.gui._state import (
    ROI_LAYER,
    ROI_SHAPE_LAYER,
    ROLE_KEY,
    AnalysisState,
    axis_labels,
    roi_layer_kwargs,
    same_layer,
)

if TYPE_CHECKING:
    import napari

__all__ = ["RoiWidget"]


class RoiWidget(QWidget):
    """Pick the frame stack and the ROI corners; draws the ordered ROI quadrilateral.

    The corners live in the Points layer "ROI corners", so the user can click, drag or
    delete them with napari's own tools; every change re-orders them and redraws the
    "ROI" Shapes layer.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self._roi_layer: Points | None = None
        self._last_error = ""

        self.image_combo = QComboBox()

        def open_folder(folder=Path()) -> None:
            self._open_folder(folder)

        # The real type, not this module's postponed string, for magicgui to pick a widget.
        open_folder.__annotations__ = {"folder": Path, "return": None}
        self.open_frames = magicgui(
            open_folder,
            call_button="Open frames",
            folder={"mode": "d", "label": "Folder"},
        )
        self.open_frames.tooltip = (
            "Open a folder of frames (images or camera RAW) with this plugin's reader, "
            "without napari's reader choice"
        )
        self.open_frames.margins = (0, 0, 0, 0)
        self.pick_button = QPushButton("Click corners")
        self.pick_button.setToolTip("Add the 4 corner dots of the grid on frame 0, in any order")
        self.clear_button = QPushButton("Clear")
        self.status = QLabel("Open a frame sequence, then click the 4 corner dots.")
        self.status.setWordWrap(True)
        buttons = QHBoxLayout()
        buttons.addWidget(self.pick_button)
        buttons.addWidget(self.clear_button)
        form = QFormLayout(self)
        form.addRow(self.open_frames.native)
        form.addRow("Frames", self.image_combo)
        form.addRow(buttons)
        form.addRow(self.status)

        self.image_combo.currentIndexChanged.connect(self._on_image_chosen)
        self.pick_button.clicked.connect(self.start_picking)
        self.clear_button.clicked.connect(self.clear)
        viewer.layers.events.inserted.connect(self._on_layers_changed)
        viewer.layers.events.removed.connect(self._on_layers_changed)
        self._on_layers_changed()
        self.propose_button = add_propose_button(self)
        self.live = add_live_toggle(self)

    # -- frames ---------------------------------------------------------------------
    def _open_folder(self, folder: Path) -> None:
        """Open ``folder`` as one frame sequence and analyse it (its frames chosen)."""
        if not folder.is_dir() or folder == Path():
            show_error(f"Open frames: choose a folder of frames ({folder} is not one)")
            return
        try:
            layers = self.viewer.open(str(folder), plugin="napari-paperstrain")
        except ValueError as exc:
            # A folder without frames: no reader takes it (one line, as the reader's own).
            show_error(f"Open frames: {' '.join(str(exc).split())}")
            return
        images = [x for x in layers if isinstance(x, Image)]
        if images:
            self.image_combo.setCurrentText(images[-1].name)

    def _image_layers(self) -> list[Image]:
        return [
            layer
            for layer in self.viewer.layers
            if isinstance(layer, Image) and ROLE_KEY not in layer.metadata and not layer.rgb
        ]

    def _on_layers_changed(self, event=None) -> None:
        names = [layer.name for layer in self._image_layers()]
        current = self.image_combo.currentText()
        self.image_combo.blockSignals(True)
        self.image_combo.clear()
        self.image_combo.addItems(names)
        if current in names:
            self.image_combo.setCurrentText(current)
        self.image_combo.blockSignals(False)
        # Never add layers while layers are being removed: closing the viewer removes them
        # one by one, and re-adding the ROI outline would never let it finish.
        removing = event is not None and event.type == "removed"
        self._on_image_chosen(removed=removing)
        layer = self.viewer.layers[ROI_LAYER] if ROI_LAYER in self.viewer.layers else None
        self._watch_roi_layer(layer if isinstance(layer, Points) else None, draw=not removing)

    def _on_image_chosen(self, index: int | None = None, *, removed: bool = False) -> None:
        """The frames of the combo box become the analysed ones.

        Parameters
        ----------
        index : int, optional
            The combo box's (unused: its text names the layer).
        removed : bool
            The frames shown were removed (closing the viewer removes every layer): their
            corrections go without a warning, and no layer is touched.
        """
        name = self.image_combo.currentText()
        layer = self.viewer.layers[name] if name in self.viewer.layers else None
        if not same_layer(layer, self.state.image_layer):
            switched = self.state.image_layer is not None and layer is not None
            if switched and not removed and self._roi_layer is not None:
                # The corners are dots of the other frames: here they would be off the
                # dots, and the preview would blame a corner the user never clicked.
                self.clear()
            self.state.set_image(layer, quiet=removed)
            # napari opens a stack on its middle frame, but the ROI belongs to frame 0.
            self._show_frame0()
            if switched and not removed:
                self.status.setText(
                    "Other frames: click their 4 corner dots on frame 0 (or Propose ROI)."
                )

    def _show_frame0(self) -> None:
        if self.state.frame_ndim == 3:
            step = list(self.viewer.dims.current_step)
            step[len(step) - 3] = 0
            self.viewer.dims.current_step = tuple(step)

    # -- corners --------------------------------------------------------------------
    def _watch_roi_layer(self, layer: Points | None, draw: bool = True) -> None:
        if same_layer(layer, self._roi_layer):
            return
        if self._roi_layer is not None:
            self._roi_layer.events.data.disconnect(self._on_corners_edited)
        self._roi_layer = layer
        if layer is not None:
            layer.events.data.connect(self._on_corners_edited)
        self.update_roi(draw=draw)

    def roi_layer(self) -> Points:
        """The "ROI corners" layer, created (2-D, on every frame) if missing."""
        if self._roi_layer is None:
            layer = self.viewer.add_points(
                np.empty((0, 2)), name=ROI_LAYER, ndim=2, **roi_layer_kwargs()
            )
            self._watch_roi_layer(layer)
        assert self._roi_layer is not None
        return self._roi_layer

    def start_picking(self) -> None:
        """Select the corners layer in add mode on frame 0."""
        layer = self.roi_layer()
        self._show_frame0()
        self.viewer.layers.selection.active = layer
        layer.mode = "add"

    def clear(self) -> None:
        if self._roi_layer is not None:
            self._roi_layer.data = np.empty((0, self._roi_layer.ndim))

    def _on_corners_edited(self, event) -> None:
        # Dragging emits "changing" on every mouse move; redraw then too (it is cheap), but
        # leave the heavier steps (preview) to the final "changed".
        self.update_roi()

    def update_roi(self, draw: bool = True) -> np.ndarray | None:
        """Order the clicked corners, redraw the ROI quadrilateral and publish it.

        Parameters
        ----------
        draw : bool
            Update the "ROI" Shapes layer (False: only clear it if present).

        Returns
        -------
        ndarray (4, 2) or None
            The ordered corners (row, col), or None while there are not exactly 4 valid ones.
        """
        points = np.empty((0, 2)) if self._roi_layer is None else self._roi_layer.data[:, -2:]
        corners = None
        if len(points) < 4:
            self.status.setText(
                f"{len(points)} of 4 corners: click the corner dots of the grid on frame 0."
            )
        elif len(points) > 4:
            self.status.setText(f"{len(points)} corners: delete all but 4.")
        else:
            try:
                corners = order_corners(points)
            except ValueError as exc:
                self._error(str(exc))
            else:
                self._last_error = ""
                # Off the frame: the preview reports it (once); this label must not read
                # like a good ROI meanwhile.
                self.status.setText(_outside(corners, self.state) or _described(corners))
                self._stop_adding()
        self._draw(corners if draw else None)
        if not _same(corners, self.state.corners):
            self.state.set_corners(corners)
        return corners

    def _stop_adding(self) -> None:
        """The fourth corner is in: leave add mode, or the next click adds a fifth."""
        layer = self._roi_layer
        if layer is not None and layer.mode == "add":
            # After napari's own handler of this click, which still expects add mode.
            QTimer.singleShot(0, lambda: layer.mode == "add" and setattr(layer, "mode", "select"))

    def _draw(self, corners: np.ndarray | None) -> None:
        exists = ROI_SHAPE_LAYER in self.viewer.layers
        if corners is None:
            if exists:
                self.viewer.layers[ROI_SHAPE_LAYER].data = []
            return
        if exists:
            layer = self.viewer.layers[ROI_SHAPE_LAYER]
            # (data, type) pairs: a bare array would become a rectangle once emptied.
            layer.data = [(corners, "polygon")]
            return
        self.viewer.add_shapes(
            [corners],
            shape_type="polygon",
            name=ROI_SHAPE_LAYER,
            edge_color="yellow",
            edge_width=1.5,
            face_color="transparent",
            opacity=0.8,
            axis_labels=axis_labels(2),
            metadata={ROLE_KEY: "roi_shape"},
        )
        # The shapes layer must not take the clicks meant for the corners layer.
        if self._roi_layer is not None:
            self.viewer.layers.selection.active = self._roi_layer

    def _error(self, message: str) -> None:
        self.status.setText(message)
        if message != self._last_error:
            # Only once per distinct problem: every drag step would repeat it otherwise.
            show_error(message)
            self._last_error = message


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is b
    return a.shape == b.shape and np.array_equal(a, b)


def _described(corners: np.ndarray) -> str:
    size = np.ptp(corners, axis=0)
    return (
        f"ROI {size[1]:.0f} x {size[0]:.0f} px; top-left corner at "
        f"(row {corners[0, 0]:.0f}, col {corners[0, 1]:.0f})."
    )


def _outside(corners: np.ndarray, state: AnalysisState) -> str | None:
    """ "ROI corner ... is off the frame" for the first corner off the frame, or None."""
    layer = state.image_layer
    if layer is None:
        return None
    rows, cols = layer.data.shape[-2:]
    k = corner_outside(corners, (rows, cols))  # the engine's own bound
    if k is None:
        return None
    name = ("top-left", "top-right", "bottom-right", "bottom-left")[k]
    r, c = corners[k]
    return (
        f"ROI {name} corner (row {r:.0f}, col {c:.0f}) is off the {rows} x {cols} px (rows x "
        "cols) frame: move it onto a dot of the grid"
    )
