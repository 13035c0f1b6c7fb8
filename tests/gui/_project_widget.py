"""The analysis widget of the project GUI tests: docked on a new viewer, saving a project."""

from __future__ import annotations

import time
from pathlib import Path

from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget


def open_widget(make_napari_viewer, folder: Path | None = None) -> PaperStrainWidget:
    """The analysis widget docked on a new viewer, with ``folder``'s frames opened in it.

    Parameters
    ----------
    make_napari_viewer : callable
        napari's viewer fixture.
    folder : Path, optional
        Frames to open with the plugin's reader; none if not given.
    """
    viewer = make_napari_viewer()
    if folder is not None:
        viewer.open(folder, plugin="napari-paperstrain")
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    return widget


def save(widget: PaperStrainWidget, path: Path, qtbot) -> float:
    """Save the widget's project to ``path`` and wait for its worker; the seconds taken."""
    t0 = time.perf_counter()
    with qtbot.waitSignal(widget.project.saved, timeout=60000):
        assert widget.project.save_to(path) is not None
    qtbot.waitUntil(lambda: widget.project.worker is None, timeout=10000)
    return time.perf_counter() - t0
