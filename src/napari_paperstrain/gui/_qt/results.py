"""Step 5: strain maps over the frames, the summary, and the export of the results.

A strain map is an (F, R, C) image with one pixel per grid node. Its affine maps pixel
(r, c) onto the dot of node (r, c): the least-squares affine fit of the nodes' positions
in the frame shown, so the map sits on the dots even on a rotated or sheared grid, and
follows the specimen as it stretches.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from napari.utils.notifications import show_error, show_info
from qtpy.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from napari_paperstrain.engine import measure
from napari_paperstrain.gui._messages import in_gui_terms
from napari_paperstrain.gui._reader import FRAME_PATHS_KEY
from napari_paperstrain.gui._stale import Staleness, staleness
from napari_paperstrain.gui._state import (
    ROLE_KEY,
    AnalysisState,
    remove_result_layers,
    upsert_layer,
)
from napari_paperstrain.gui._summary import summary_text

if TYPE_CHECKING:
    import napari

    from napari_paperstrain.engine import Analysis

__all__ = ["STRAIN_LAYERS", "ResultsWidget", "grid_affine", "strain_fields"]

#: Layer name -> what it shows.
STRAIN_LAYERS = {
    "eps_x": "local strain across the tensile direction (eq. 8)",
    "eps_y": "local strain along the tensile direction (eq. 8)",
    "exy": "tensor shear strain",
}


def strain_fields(analysis: Analysis) -> dict[str, np.ndarray]:
    """The (F, R, C) fields shown as strain maps, by layer name."""
    s = analysis.strain
    return {"eps_x": s.eps_x, "eps_y": s.eps_y, "exy": s.tensor["exy"]}


def grid_affine(positions: np.ndarray, valid: np.ndarray, stack: bool = True) -> np.ndarray:
    """Affine matrix taking grid index (r, c) to the pixel (row, col) of the node's dot.

    Parameters
    ----------
    positions : ndarray (R, C, 2)
        Dot positions of one frame (NaN where lost).
    valid : ndarray (R, C) bool
    stack : bool
        Return the 4x4 matrix of an (F, R, C) layer (frame axis unchanged), else 3x3.

    Returns
    -------
    ndarray
        Homogeneous affine matrix for napari's ``affine``.
    """
    good = valid & np.isfinite(positions).all(axis=-1)
    rc = np.argwhere(good).astype(float)
    if len(rc) < 3:
        raise ValueError("too few tracked dots to place the strain map on the frame")
    design = np.column_stack([rc, np.ones(len(rc))])
    coef, *_ = np.linalg.lstsq(design, positions[good], rcond=None)
    m2 = np.eye(3)
    m2[:2, :2] = coef[:2].T
    m2[:2, 2] = coef[2]
    if not stack:
        return m2
    m3 = np.eye(4)
    m3[1:, 1:] = m2
    return m3


def holds_results(folder: Path) -> bool:
    """Whether ``folder`` is a folder with files in it (results, or anything else)."""
    return folder.is_dir() and any(folder.iterdir())


def _limit(field: np.ndarray) -> float:
    finite = np.abs(field[np.isfinite(field)])
    if finite.size == 0:
        return 1e-3
    # A lost dot can give one wild value; the 99.5th percentile keeps the colours usable.
    return float(max(np.percentile(finite, 99.5), 1e-6))


class ResultsWidget(QWidget):
    """Adds the strain maps when an analysis arrives; exports results and figures.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    save_figure : callable, optional
        ``save_figure(path)`` writes the plots (PNG or SVG by suffix).
    """

    def __init__(
        self, viewer: napari.viewer.Viewer, state: AnalysisState, save_figure=None
    ) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self._save_figure = save_figure

        self.summary = QLabel("No results yet: track the frames first.")
        self.summary.setWordWrap(True)
        self.stale = QLabel("")
        self.stale.setWordWrap(True)
        self.stale.setStyleSheet("color: #ff6060; font-weight: bold")
        self.stale.hide()
        self.recompute_button = QPushButton("Recompute strains")
        self.recompute_button.setToolTip(
            "Measure the same tracks over the new Base m / fit fraction (no tracking)"
        )
        self.recompute_button.hide()
        self._overlay_text: str | None = None  # what this widget put on the canvas
        self.export_button = QPushButton("Export results...")
        self.figure_button = QPushButton("Save figure...")
        self.export_button.setEnabled(False)
        self.figure_button.setEnabled(False)
        row = QHBoxLayout()
        row.addWidget(self.export_button)
        row.addWidget(self.figure_button)
        layout = QVBoxLayout(self)
        layout.addWidget(self.stale)
        layout.addWidget(self.recompute_button)
        layout.addWidget(self.summary)
        layout.addLayout(row)
        self.recompute_button.clicked.connect(self.recompute)

        self.export_button.clicked.connect(self._ask_export)
        self.figure_button.clicked.connect(self._ask_figure)
        state.analysis_changed.connect(self.show_analysis)
        viewer.dims.events.current_step.connect(self._follow_frame)

    def show_analysis(self, analysis: Analysis | None) -> None:
        """Add or update the strain-map layers and the summary."""
        has = analysis is not None
        self.export_button.setEnabled(has)
        self.figure_button.setEnabled(has and self._save_figure is not None)
        if analysis is None:
            # No analysis (other frames chosen, a project without results): none shown.
            remove_result_layers(self.viewer)
            self.summary.setText("No results yet: track the frames first.")
            return
        stack = self.state.frame_ndim == 3
        try:
            affine = grid_affine(analysis.positions[0], analysis.valid[0], stack)
        except ValueError as exc:
            show_error(str(exc))
            return
        for name, field in strain_fields(analysis).items():
            data = field if stack else field[0]
            lim = _limit(field)
            layer = upsert_layer(
                self.viewer,
                name,
                "image",
                data,
                colormap="coolwarm",
                contrast_limits=[-lim, lim],
                opacity=0.6,
                interpolation2d="nearest",
                affine=affine,
                visible=name == "eps_y",
                refresh=("contrast_limits",),
                metadata={ROLE_KEY: "strain", "description": STRAIN_LAYERS[name]},
            )
            layer.affine = affine
            layer.events.visible.connect(self._follow_frame)  # once: napari ignores repeats
        self.summary.setText(summary_text(analysis))
        self._follow_frame()

    def refresh_staleness(self, *args) -> Staleness:
        """Mark the results out of date when their inputs are no longer those on screen.

        The mark is a red line over the summary and the same line on the canvas; when
        only the strain base or the fit's fraction changed, "Recompute strains" measures
        the same tracks again.
        """
        state = self.state
        if state.analysis is None or state.image_layer is None:
            now = Staleness()
        else:
            now = staleness(state.analysis_inputs, state.inputs())
        message = now.message()
        self.stale.setText(message)
        self.stale.setVisible(not now.current)
        # Plates applied: measuring again would drop them; tracking again re-applies them.
        plain = state.rig is None and state.restored_rig is None
        self.recompute_button.setVisible(now.remeasure and plain)
        self._show_on_canvas(message)
        return now

    def _text_overlay(self):
        """The canvas's text overlay (napari >= 0.9 ``canvas.overlays``, else the older
        ``text_overlay``), or None."""
        canvas = getattr(self.viewer, "canvas", None)
        overlays = getattr(canvas, "overlays", None)
        if overlays is not None and "text" in overlays:
            return overlays["text"]
        return getattr(self.viewer, "text_overlay", None)

    def _show_on_canvas(self, message: str) -> None:
        overlay = self._text_overlay()
        if overlay is None:
            return
        if message:
            overlay.text, overlay.color, overlay.visible = message, "#ff6060", True
            overlay.position = "top_center"
            self._overlay_text = message
        elif self._overlay_text is not None:
            if overlay.text == self._overlay_text:  # the user's own text stays
                overlay.visible, overlay.text = False, ""
            self._overlay_text = None

    def recompute(self) -> None:
        """Measure the tracks of the results shown over the Base m and fraction on screen."""
        a, params = self.state.analysis, self.state.params
        if a is None:
            return
        tracks = a.tracks
        if tracks.params.min_strain_fraction != params.min_strain_fraction:
            fraction = params.min_strain_fraction
            tracks = replace(tracks, params=replace(tracks.params, min_strain_fraction=fraction))
        try:
            new = measure(tracks, base_m=params.base_m)
        except ValueError as exc:
            show_error(f"Recomputing failed: {in_gui_terms(' '.join(str(exc).split()))}")
            return
        run = self.state.analysis_inputs
        if run is not None:
            # The same frames, corners and corrections: only what was measured differs.
            self.state.begin_run(replace(run, params=self.state.inputs().params))
        self.state.set_analysis(new)

    def _follow_frame(self, event=None) -> None:
        a = self.state.analysis
        if a is None or self.state.frame_ndim != 3:
            return
        f = min(self.state.current_frame(), a.n_frames - 1)
        try:
            affine = grid_affine(a.positions[f], a.valid[f])
        except ValueError:
            return  # the dots of this frame were lost: keep the last placement
        for name in STRAIN_LAYERS:
            if name in self.viewer.layers:
                layer = self.viewer.layers[name]
                # A hidden map follows when it is shown (its visible event): moving all
                # three on every step cost a redraw each, and a step 4 times bare napari.
                if layer.visible:
                    layer.affine = affine

    def export_results(self, folder: str | Path, *, replace: bool = False) -> dict[str, Path]:
        """Write markers.csv, strain.csv, summary.json and fields.npz as the folder ``folder``.

        The command line's rules for a results folder (``--out``): the folder is written
        as a whole, and only a folder of result files (or an empty one) is replaced.

        Parameters
        ----------
        folder : path
            The results folder (created if missing).
        replace : bool
            Replace the results a folder already holds (the user was asked).

        Returns
        -------
        dict
            File role to its path in ``folder``.

        Raises
        ------
        ValueError
            Nothing to export, a folder holding other files (the frames' own folder) or
            not writable, or results there and ``replace`` False (one line each).
        """
        from napari_paperstrain.engine.io import write_results
        from napari_paperstrain.workflow import check_target, replace_dir, write_outputs

        a = self.state.analysis
        if a is None:
            raise ValueError("nothing to export: track the frames first")
        target = Path(folder)
        check_target(target)
        if not replace and holds_results(target):
            raise ValueError(
                f"results folder {target} holds results already; replace them, or choose "
                "another folder"
            )
        layer = self.state.image_layer
        paths = layer.metadata.get(FRAME_PATHS_KEY) if layer is not None else None
        names = [Path(p).name for p in paths] if paths and len(paths) == a.n_frames else None
        written: dict[str, Path] = {}

        def fill(tmp: Path) -> None:
            written.update(write_results(a, tmp, names))
            # The columns the command line's run adds after the standard ones.
            write_outputs(tmp, a, None, names or [""] * a.n_frames)

        replace_dir(target, fill)
        return {role: target / path.name for role, path in written.items()}

    def _ask_export(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Export results to folder")
        if not folder:
            return
        from napari_paperstrain.workflow import check_target

        try:
            check_target(Path(folder))  # the frames' folder, say: refused, not asked about
        except ValueError as exc:
            show_error(f"Export failed: {' '.join(str(exc).split())}")
            return
        replace = False
        if holds_results(Path(folder)):
            answer = QMessageBox.question(
                self,
                "Replace results?",
                f"{folder} holds results already. Replace them?",
            )
            if answer != QMessageBox.StandardButton.Yes:
                return
            replace = True
        try:
            written = self.export_results(folder, replace=replace)
        except (OSError, ValueError) as exc:
            show_error(f"Export failed: {' '.join(str(exc).split())}")
            return
        show_info(f"paperstrain: wrote {len(written)} files to {folder}")

    def _ask_figure(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, "Save figure", "paperstrain.png", "PNG (*.png);;SVG (*.svg)"
        )
        if not path or self._save_figure is None:
            return
        try:
            self._save_figure(path)
        except (OSError, ValueError) as exc:
            show_error(f"Saving the figure failed: {' '.join(str(exc).split())}")
