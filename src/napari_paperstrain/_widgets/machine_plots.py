"""The testing machine's plots, live: the synchronisation (Fig. 4b) and force against strain.

They are drawn by :mod:`.._plots_machine`, the code of the CLI's ``sync.png`` and
``force_strain.png``, so napari and the CLI show the same curves. The current frame is
marked on both and follows the frame slider.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg, NavigationToolbar2QT
from matplotlib.figure import Figure
from napari.utils.notifications import show_error
from qtpy.QtWidgets import (
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QPushButton,
    QSizePolicy,
    QVBoxLayout,
    QWidget,
)

from .._plots_machine import (
    draw_force,
    draw_sync,
    has_force,
    has_stress,
    has_sync,
    jaw_as_crosshead,
)
from ._blit import FrameBlitter
from ._state import AnalysisState

if TYPE_CHECKING:
    import napari
    from matplotlib.axes import Axes

    from ..engine.rig import RigResult

__all__ = ["MachinePlotsWidget"]

_FORCE, _STRESS = "Force (N)", "Tensile stress (MPa)"


def _compact(*axes: Axes) -> None:
    """Dock-sized text: the shared drawing code keeps the PNGs' sizes, too large here."""
    for ax in axes:
        ax.title.set_fontsize(8)
        ax.xaxis.label.set_fontsize(8)
        ax.yaxis.label.set_fontsize(8)
        ax.tick_params(labelsize=7)


def _placeholder(ax: Axes, title: str, text: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes,
            fontsize=8, color="0.5", wrap=True)  # fmt: skip


class MachinePlotsWidget(QWidget):
    """A matplotlib canvas with the sync (left) and force or stress against strain (right).

    It shows :attr:`AnalysisState.rig`, redrawn whenever the analysis changes. As in
    :class:`.plots.PlotsWidget`, the current frame's markers are "animated" and blitted
    onto the saved background, so following the frame slider costs a few ms, not a full
    draw.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState

    Attributes
    ----------
    rig : RigResult or None
        What the plots show.
    curves : dict of str to Line2D
        The drawn curves: ``crosshead``, ``jaw``, ``residual`` (sync) and ``sy``, ``sx``,
        ``break`` (force), those present.
    shown_frame : int or None
    sync_marker, force_marker : Line2D or None
        The rings around the shown frame's jaw point, and its (Sy, F) and (Sx, F) points.
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer, self.state = viewer, state
        self.rig: RigResult | None = None
        self.curves: dict = {}
        self.shown_frame: int | None = None
        self.sync_marker = self.force_marker = self.frame_label = None
        self._dock = None
        self.figure = Figure(figsize=(7.5, 3.0), layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.blitter = FrameBlitter(self.canvas, self._frame_artists)
        self.canvas.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.canvas.setMinimumHeight(220)
        self.toolbar = NavigationToolbar2QT(self.canvas, self)
        self.quantity = QComboBox()
        self.quantity.addItems([_FORCE, _STRESS])
        self.quantity.setToolTip("Tensile stress needs the specimen's width and thickness")
        self.export_button = QPushButton("Export figure...")
        controls = QHBoxLayout()
        controls.addWidget(self.quantity)
        controls.addStretch(1)
        controls.addWidget(self.export_button)
        layout = QVBoxLayout(self)
        layout.addWidget(self.toolbar)
        layout.addLayout(controls)
        layout.addWidget(self.canvas)
        self.show_rig(None)
        self.quantity.currentTextChanged.connect(lambda _: self.show_rig(self.rig))
        self.export_button.clicked.connect(self._ask_export)
        state.analysis_changed.connect(lambda _: self.show_rig(state.rig))
        viewer.dims.events.current_step.connect(self._on_step)

    # -- the artists that follow the frame (FrameBlitter redraws them) --------------------

    def _frame_artists(self) -> list:
        artists = (self.sync_marker, self.force_marker, self.frame_label)
        return [a for a in artists if a is not None]

    # -- drawing --------------------------------------------------------------------------

    def show_rig(self, rig: RigResult | None) -> None:
        """Redraw both plots for a plates result (None: say what they need)."""
        self.rig, self.curves = rig, {}
        self.sync_marker = self.force_marker = self.frame_label = None
        self.shown_frame = None
        self.blitter.forget()  # new axes: the next update is a full draw
        stress_ok = rig is not None and has_stress(rig)
        self.quantity.setEnabled(stress_ok)
        self.figure.clear()
        left, right = self.figure.subfigures(1, 2, wspace=0.02)
        if rig is not None and has_sync(rig):
            top, bottom = left.subplots(2, 1, sharex=True, height_ratios=(3, 1))
            self.curves.update(draw_sync(top, bottom, rig, legend_loc="lower right"))
            (self.sync_marker,) = top.plot([], [], "o", ms=9, mfc="none", mec="k",
                                           mew=1.5, animated=True)  # fmt: skip
            _compact(top, bottom)
        else:
            why = (
                "apply plates and a machine log (step 6) to see them"
                if rig is None or rig.log is None
                else "the time shift was given, not found from the moving plate"
            )
            _placeholder(left.subplots(), "Synchronisation (Fig. 4b)", why)
        if rig is not None and has_force(rig):
            ax = right.subplots()
            stress = stress_ok and self.quantity.currentText() == _STRESS
            # Sy and Sx rise from the origin to either side: a V, empty below its arms.
            self.curves.update(draw_force(ax, rig, stress=stress, legend_loc="lower right"))
            (self.force_marker,) = ax.plot([], [], "o", ms=9, mfc="none", mec="k",
                                           mew=1.5, animated=True)  # fmt: skip
            self.frame_label = ax.text(0.5, 0.96, "", transform=ax.transAxes, ha="center",
                                       va="top", fontsize=8, animated=True)  # fmt: skip
            ax.set_title("Force against optical strain", fontsize=9)
            _compact(ax)
        else:
            _placeholder(right.subplots(), "Force against strain", "needs a machine log")
        self.canvas.draw_idle()
        self._on_step()

    def _on_step(self, event=None) -> None:
        rig = self.rig
        if rig is None or (self.sync_marker is None and self.force_marker is None):
            return
        f = min(self.state.current_frame(), rig.analysis.n_frames - 1)
        if f == self.shown_frame:
            return
        self.shown_frame = f
        if self.sync_marker is not None:
            self.sync_marker.set_data([rig.time_s[f] + rig.sync.dt], [jaw_as_crosshead(rig)[f]])
        if self.force_marker is not None:
            s, y = rig.analysis.strain, self.curves["sy"].get_ydata()
            self.force_marker.set_data(100 * np.array([s.mean_y[f], s.mean_x[f]]), [y[f], y[f]])
            self.frame_label.set_text(f"frame {f}")
        self.blitter.blit()

    # -- docking and export ---------------------------------------------------------------

    def dock(self) -> None:
        """Dock the plots at the bottom of the viewer window, as a tab beside the strain
        plots (once; later calls bring the tab to the front)."""
        window = getattr(self.viewer, "window", None)
        if window is None:  # a headless ViewerModel: nothing to dock into
            return
        if self._dock is None:
            self._dock = window.add_dock_widget(
                self, name="Machine plots", area="bottom", tabify=True
            )
        self._dock.show()
        self._dock.raise_()

    def save(self, path: str | Path) -> Path:
        """Write the figure, frame markers included; the format follows the suffix (.png,
        .svg, .pdf)."""
        path = Path(path)
        if path.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise ValueError(f"{path.name}: save the figure as .png, .svg or .pdf")
        # Animated artists are left out of ordinary draws, savefig's included.
        artists = self._frame_artists()
        for artist in artists:
            artist.set_animated(False)
        try:
            self.figure.savefig(path, dpi=150)
        finally:
            for artist in artists:
                artist.set_animated(True)
            self.canvas.draw_idle()
        return path

    def _ask_export(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, "Export machine plots", "machine_plots.png", "PNG (*.png);;SVG (*.svg)"
        )
        if not path:
            return
        try:
            self.save(path)
        except (OSError, ValueError) as exc:
            show_error(f"Exporting the figure failed: {' '.join(str(exc).split())}")
