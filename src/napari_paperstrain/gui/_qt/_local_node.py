"""The grid node whose local strains the force plot follows: spin boxes, or a clicked marker.

The row and column spin boxes give the node (0-based, as ``grid_row`` and ``grid_col``
of markers.csv and of the "Tracked markers" layer's features); **Centre** and **Largest
strain** set them to the nodes ``paperstrain analyze`` plots by default. Selecting a
marker of the "Tracked markers" layer (its select mode, a click) selects its node, through
the layer's public ``selected_data`` events. Only nodes with a local strain can be
chosen: those at least ``m`` pitches inside the grid (the strain base is ``2 m``).
"""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING

from qtpy.QtCore import Signal
from qtpy.QtWidgets import QCheckBox, QHBoxLayout, QPushButton, QSpinBox, QWidget

from napari_paperstrain.engine import LocalStrainError
from napari_paperstrain.engine.strain import (
    NodeChoice,
    centre_node,
    max_strain_node,
    strain_fields,
)
from napari_paperstrain.gui._state import ROLE_KEY, layer_key

if TYPE_CHECKING:
    import napari
    from napari.layers import Layer

    from napari_paperstrain.engine import Analysis

__all__ = ["LocalNodeControls"]


class LocalNodeControls(QWidget):
    """A check box, row and column spin boxes and the Centre / Largest strain buttons.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
        Its "Tracked markers" layer, present or added later, selects nodes.

    Attributes
    ----------
    changed : Signal
        Emitted once per change of the node or of the check box.
    """

    changed = Signal()

    def __init__(self, viewer: napari.viewer.Viewer) -> None:
        super().__init__()
        self.viewer = viewer
        self._shape: tuple[int, int] | None = None
        self._nodes: dict[str, tuple[int, int]] = {}  # "centre" and "max" of the analysis
        self._hooked: set[int] = set()
        self.enabled = QCheckBox("Local strain at node")
        self.enabled.setChecked(True)
        self.enabled.setToolTip(
            "Plot eyy and exx of one grid node against force; select a tracked marker "
            "to follow its node"
        )
        self.row, self.col = QSpinBox(), QSpinBox()
        self.row.setPrefix("row ")
        self.col.setPrefix("col ")
        self.centre_button = QPushButton("Centre")
        self.max_button = QPushButton("Largest strain")
        self.max_button.setToolTip("The node with the largest eyy in the last frame with strains")
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        for w in (self.enabled, self.row, self.col, self.centre_button, self.max_button):
            layout.addWidget(w)
        layout.addStretch(1)
        self.set_analysis(None)

        self.enabled.toggled.connect(lambda _: self._sync_enabled())
        self.row.valueChanged.connect(lambda _: self.changed.emit())
        self.col.valueChanged.connect(lambda _: self.changed.emit())
        self.centre_button.clicked.connect(lambda: self._go("centre"))
        self.max_button.clicked.connect(lambda: self._go("max"))
        for layer in viewer.layers:
            self._hook(layer)
        viewer.layers.events.inserted.connect(lambda event: self._hook(event.value))

    # -- the node ---------------------------------------------------------------------------

    def set_analysis(self, analysis: Analysis | None) -> None:
        """Fit the spin boxes to an analysis's grid (a new grid: its centre node).

        Does not emit :attr:`changed`: the caller redraws with the new analysis anyway.
        """
        self._nodes = {}
        # None leaves the boxes as they are: the node chosen stays through re-tracking
        # and re-applying plates on one grid.
        if analysis is not None:
            fields = strain_fields(analysis)
            try:
                self._nodes = {"centre": centre_node(fields), "max": max_strain_node(fields)}
            except LocalStrainError:
                pass  # a grid too small for the strain base: nothing to follow
        if self._nodes:
            m, shape = analysis.params.base_m, analysis.grid_shape
            for box, n in zip((self.row, self.col), shape, strict=True):
                box.blockSignals(True)
                box.setRange(m, n - 1 - m)  # the nodes with a local strain
                box.blockSignals(False)
            if shape != self._shape:
                self._set(*self._nodes["centre"], emit=False)
            self._shape = shape
        self._sync_enabled(emit=False)

    def choice(self) -> NodeChoice | None:
        """The node to plot, or None (unchecked, or no grid with local strains)."""
        if not self.enabled.isChecked() or not self._nodes:
            return None
        return NodeChoice.node(self.row.value(), self.col.value())

    def set_node(self, row: int, col: int) -> None:
        """Follow node (row, col), or the nearest one with a local strain."""
        if self._nodes:
            self._follow(row, col)

    def _set(self, row: int, col: int, emit: bool = True, force: bool = False) -> None:
        before = (self.row.value(), self.col.value())
        for box, v in ((self.row, row), (self.col, col)):
            box.blockSignals(True)
            box.setValue(int(v))  # clamped to the range: the nearest node with a strain
            box.blockSignals(False)
        if emit and (force or (self.row.value(), self.col.value()) != before):
            self.changed.emit()

    def _follow(self, row: int, col: int) -> None:
        """Check the box and follow (row, col): one :attr:`changed` for both."""
        was_on = self.enabled.isChecked()
        self.enabled.blockSignals(True)
        self.enabled.setChecked(True)
        self.enabled.blockSignals(False)
        self._sync_enabled(emit=False)
        self._set(row, col, force=not was_on)

    def _go(self, which: str) -> None:
        if which in self._nodes:
            self._follow(*self._nodes[which])

    def _sync_enabled(self, emit: bool = True) -> None:
        on = bool(self._nodes)
        self.enabled.setEnabled(on)
        for w in (self.row, self.col, self.centre_button, self.max_button):
            w.setEnabled(on and self.enabled.isChecked())
        if emit:
            self.changed.emit()

    # -- a marker selected in the "Tracked markers" layer -------------------------------------

    def _hook(self, layer: Layer) -> None:
        # By role, not name: the user may rename the layer.
        if layer.metadata.get(ROLE_KEY) != "markers" or layer_key(layer) in self._hooked:
            return
        self._hooked.add(layer_key(layer))
        layer.selected_data.events.items_changed.connect(partial(self._on_selected, layer))

    def _on_selected(self, layer: Layer, *_) -> None:
        selected = layer.selected_data
        index = selected.active
        if index is None and len(selected) == 1:
            index = next(iter(selected))
        features = layer.features
        if index is None or "grid_row" not in features or not 0 <= index < len(features):
            return  # several markers (a box), or none: keep the node
        self.set_node(int(features["grid_row"].iloc[index]), int(features["grid_col"].iloc[index]))
