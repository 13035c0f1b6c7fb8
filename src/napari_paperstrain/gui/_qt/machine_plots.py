"""The testing machine's plots, live: the synchronisation (Fig. 4b) and force against strain.

They are drawn by :mod:`.._plots_machine`, the code of the CLI's ``sync.png`` and
``force_strain.png``, so napari and the CLI show the same curves. The current frame is
marked on both and follows the frame slider. The force plot also shows the local strains
``eyy`` and ``exx`` of one grid node, chosen with the spin boxes or by selecting a tracked
marker (:mod:`._local_node`).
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

from napari_paperstrain.engine.strain import LocalCurve, local_curves
from napari_paperstrain.gui._blit import FrameBlitter
from napari_paperstrain.gui._qt._local_node import LocalNodeControls
from napari_paperstrain.gui._state import AnalysisState
from napari_paperstrain.workflow import (
    LOCAL_DRAWN,
    draw_force,
    draw_sync,
    has_force,
    has_stress,
    has_sync,
    jaw_as_crosshead,
)

if TYPE_CHECKING:
    import napari
    from matplotlib.axes import Axes

    from napari_paperstrain.engine.rig import RigResult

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

    It shows :attr:`AnalysisState.shown_rig` (the plates applied, or those of an opened
    project's results), redrawn whenever the analysis changes. As in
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
        ``break``, ``local0_eyy``, ``local0_exx`` (force), those present.
    local : LocalNodeControls
        The node whose local strains are drawn.
    local_curve : LocalCurve or None
        Its strains per frame, as drawn.
    shown_frame : int or None
    sync_marker, force_marker, local_marker : Line2D or None
        The rings around the shown frame's jaw point, its (Sy, F) and (Sx, F) points, and
        its (eyy, F) and (exx, F) points of the node.
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer, self.state = viewer, state
        self.rig: RigResult | None = None
        self.curves: dict = {}
        self.local_curve: LocalCurve | None = None
        self.shown_frame: int | None = None
        self.sync_marker = self.force_marker = self.local_marker = self.frame_label = None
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
        self.local = LocalNodeControls(viewer)
        controls = QHBoxLayout()
        controls.addWidget(self.quantity)
        controls.addWidget(self.local, 1)
        controls.addWidget(self.export_button)
        layout = QVBoxLayout(self)
        layout.addWidget(self.toolbar)
        layout.addLayout(controls)
        layout.addWidget(self.canvas)
        self.show_rig(None)
        self.quantity.currentTextChanged.connect(lambda _: self.show_rig(self.rig))
        self.local.changed.connect(lambda: self.show_rig(self.rig))
        self.export_button.clicked.connect(self._ask_export)
        state.analysis_changed.connect(lambda _: self.show_rig(state.shown_rig))
        viewer.dims.events.current_step.connect(self._on_step)

    # -- the artists that follow the frame (FrameBlitter redraws them) --------------------

    def _frame_artists(self) -> list:
        artists = (self.sync_marker, self.force_marker, self.local_marker, self.frame_label)
        return [a for a in artists if a is not None]

    # -- drawing --------------------------------------------------------------------------

    def show_rig(self, rig: RigResult | None) -> None:
        """Redraw both plots for a plates result (None: say what they need)."""
        if rig is not self.rig:
            self.local.set_analysis(None if rig is None else rig.analysis)
        self.rig, self.curves, self.local_curve = rig, {}, None
        self.sync_marker = self.force_marker = self.local_marker = self.frame_label = None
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
            choice = self.local.choice()
            local = [] if choice is None else local_curves(rig.analysis, [choice], rig.force_n)
            self.local_curve = local[0] if local else None
            # Sy and Sx rise from the origin to either side: a V, empty below its arms.
            self.curves.update(
                draw_force(ax, rig, stress=stress, legend_loc="lower right", local=local)
            )
            (self.force_marker,) = ax.plot([], [], "o", ms=9, mfc="none", mec="k",
                                           mew=1.5, animated=True)  # fmt: skip
            if local:
                (self.local_marker,) = ax.plot([], [], "D", ms=8, mfc="none", mec="k",
                                               mew=1.2, animated=True)  # fmt: skip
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
            if self.local_marker is not None:
                x = [100 * self.local_curve.strains[key][f] for key in LOCAL_DRAWN]
                self.local_marker.set_data(x, [y[f]] * len(x))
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
        return self.blitter.save(path)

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
