"""The paper's figures, live: Poisson's ratio against strain (Fig. 6) and strain profiles
(Fig. 5) of the frame the viewer shows.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg, NavigationToolbar2QT
from matplotlib.figure import Figure
from qtpy.QtWidgets import QSizePolicy, QVBoxLayout, QWidget

from napari_paperstrain.gui._blit import FrameBlitter
from napari_paperstrain.gui._state import AnalysisState

if TYPE_CHECKING:
    import napari

    from napari_paperstrain.engine import Analysis

__all__ = ["PlotsWidget"]


class PlotsWidget(QWidget):
    """A matplotlib canvas with nu(Sy) and the strain profiles, following the current frame.

    Following the frame must keep up with the frame slider: a full redraw of the figure
    takes about 0.1 s, so the artists that change with the frame are "animated" and
    blitted onto a saved background instead (a few ms). Each full draw (first show,
    resize, toolbar zoom) saves the new background.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState

    Attributes
    ----------
    shown_frame : int or None
        The frame the plots show (None before the first analysis).
    frame_marker : matplotlib.lines.Line2D
        The ring around the shown frame's point in the nu(Sy) plot.
    frame_label : matplotlib.text.Text
        "frame f" in the corner of the profile plot.
    """

    def __init__(self, viewer: napari.viewer.Viewer, state: AnalysisState) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self.figure = Figure(figsize=(7.5, 3.0), layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.blitter = FrameBlitter(self.canvas, self._frame_artists)
        self.canvas.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.canvas.setMinimumHeight(220)
        self.toolbar = NavigationToolbar2QT(self.canvas, self)
        layout = QVBoxLayout(self)
        layout.addWidget(self.toolbar)
        layout.addWidget(self.canvas)
        self.ax_nu, self.ax_profile = self.figure.subplots(1, 2)
        self.shown_frame: int | None = None
        self.frame_marker = None
        self.frame_label = None
        self._prof_x = self._prof_y = None
        self._draw_empty()
        state.analysis_changed.connect(self.show_analysis)
        viewer.dims.events.current_step.connect(self._on_step)

    def mark_stale(self, message: str) -> None:
        """Title the figure with ``message`` (results out of date), or clear it ("")."""
        title = self.figure.get_suptitle() if hasattr(self.figure, "get_suptitle") else None
        if (title or "") == message:
            return
        self.figure.suptitle(message, color="#d03030", fontsize=9)
        self.blitter.forget()  # the background holds the old title
        self.canvas.draw_idle()

    def _frame_artists(self) -> list:
        artists = (self.frame_marker, self._prof_y, self._prof_x, self.frame_label)
        return [a for a in artists if a is not None]

    def _draw_empty(self) -> None:
        self.frame_marker = self.frame_label = self._prof_x = self._prof_y = None
        for ax, text in ((self.ax_nu, "Poisson's ratio"), (self.ax_profile, "Strain profile")):
            ax.clear()
            ax.set_title(text, fontsize=9)
            ax.text(
                0.5,
                0.5,
                "track the frames to see results",
                ha="center",
                va="center",
                transform=ax.transAxes,
                fontsize=8,
                color="0.5",
            )
        self.canvas.draw_idle()

    def show_analysis(self, analysis: Analysis | None) -> None:
        """Redraw both plots for a new analysis."""
        if analysis is None:
            self._draw_empty()
            return
        self._draw_poisson(analysis)
        self._draw_profile_axes(analysis)
        self.shown_frame = None
        self.blitter.forget()  # new axes: the next update is a full draw
        self._on_step()

    def _draw_poisson(self, a: Analysis) -> None:
        ax = self.ax_nu
        ax.clear()
        sy, nu, fit = a.strain.mean_y, a.poisson, a.fit
        used = np.zeros(len(sy), bool)
        used[fit.frames] = True
        ax.plot(
            sy[~used], nu[~used], "o", ms=4, mfc="none", color="0.55", label="frames not fitted"
        )
        ax.plot(sy[used], nu[used], "o", ms=4, color="C0", label="frames fitted")
        if np.isfinite(fit.intercept):
            x = np.array([0.0, np.nanmax(sy[used])])
            ax.plot(
                x,
                fit.intercept + fit.slope * x,
                "-",
                color="C3",
                lw=1.2,
                label=rf"fit, $\nu_0$ = {fit.intercept:.3f}",
            )
            ax.plot([0.0], [fit.intercept], "D", color="C3", ms=5)
        (self.frame_marker,) = ax.plot(
            [], [], "o", ms=10, mfc="none", mec="k", mew=1.5, animated=True
        )
        ax.set_xlabel(r"mean strain $S_y$", fontsize=8)
        ax.set_ylabel(r"$\nu = -S_x / S_y$", fontsize=8)
        ax.set_title("Poisson's ratio vs strain (Fig. 6)", fontsize=9)
        finite = nu[used][np.isfinite(nu[used])]
        if finite.size:
            # Early frames divide noise by ~0 strain; keep the axis on the fitted frames.
            pad = max(0.05, 2 * float(np.ptp(finite)))
            lo = min(finite.min(), fit.intercept if np.isfinite(fit.intercept) else np.inf)
            hi = max(finite.max(), fit.intercept if np.isfinite(fit.intercept) else -np.inf)
            ax.set_ylim(lo - pad, hi + pad)
        ax.tick_params(labelsize=7)
        # Not "best": that moves the legend with the blitted artists' data, off the
        # saved background.
        ax.legend(fontsize=7, loc="upper right")

    def _draw_profile_axes(self, a: Analysis) -> None:
        ax = self.ax_profile
        ax.clear()
        (self._prof_y,) = ax.plot(
            [], [], "o-", ms=3, color="C0", label=r"$\varepsilon_y$ (mean per row)", animated=True
        )
        (self._prof_x,) = ax.plot(
            [], [], "s--", ms=3, color="C1", label=r"$\varepsilon_x$ (mean per row)", animated=True
        )
        self.frame_label = ax.text(
            0.02, 0.96, "", transform=ax.transAxes, va="top", fontsize=8, animated=True
        )
        ax.set_title("Strain profile (Fig. 5)", fontsize=9)
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_xlabel("distance from the bottom row (mm)", fontsize=8)
        ax.set_ylabel("local strain", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="center right")
        both = np.concatenate([a.profile_y.ravel(), a.profile_x.ravel()])
        both = both[np.isfinite(both)]
        if both.size:
            lo, hi = float(both.min()), float(both.max())
            pad = 0.05 * (hi - lo) + 1e-6
            ax.set_ylim(lo - pad, hi + pad)
        d = a.profile_distance_mm[np.isfinite(a.profile_distance_mm)]
        if d.size:
            ax.set_xlim(d.min() - 0.5, d.max() + 0.5)

    def _on_step(self, event=None) -> None:
        a = self.state.analysis
        if a is None:
            return
        f = min(self.state.current_frame(), a.n_frames - 1)
        if f == self.shown_frame:
            return
        self.shown_frame = f
        self.frame_marker.set_data([a.strain.mean_y[f]], [a.poisson[f]])
        self._prof_y.set_data(a.profile_distance_mm, a.profile_y[f])
        self._prof_x.set_data(a.profile_distance_mm, a.profile_x[f])
        self.frame_label.set_text(f"frame {f}")
        self.blitter.blit()

    def save(self, path: str | Path) -> Path:
        """Write the figure; the format follows the suffix (.png, .svg, .pdf)."""
        return self.blitter.save(path)
