"""The widget as the Plugins menu opens it: napari hands it a proxied viewer.

Every layer lookup through that viewer returns a new proxy of the layer, so a widget
that compares layers with ``is`` or ``id()`` never finds the same layer twice. The other
GUI tests build the widget directly, on the real viewer; these go through
``add_plugin_dock_widget``, as a user does.
"""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

from napari_paperstrain.gui import ROI_LAYER

pytestmark = pytest.mark.gui
PLUGIN, WIDGET = "napari-paperstrain", "Paper strain analysis"


def _from_menu(viewer):
    _, widget = viewer.window.add_plugin_dock_widget(PLUGIN, WIDGET)
    return widget


def _settled(widget, qtbot) -> None:
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=30000)
    qtbot.waitUntil(lambda: not widget.tune.busy, timeout=30000)


def test_the_menu_widget_gets_a_proxied_viewer(make_napari_viewer):
    viewer = make_napari_viewer()
    widget = _from_menu(viewer)
    assert widget.viewer is not viewer  # what the tests below are about


def test_layers_coming_and_going_keep_the_frame_shown(make_napari_viewer, qtbot):
    viewer = make_napari_viewer()
    viewer.open_sample(PLUGIN, "demo_tensile_test")
    widget = _from_menu(viewer)
    _settled(widget, qtbot)
    frames = widget.state.image_layer
    viewer.dims.set_current_step(0, 12)
    viewer.add_points(np.empty((0, 2)), name="my notes")
    qtbot.wait(100)
    assert viewer.dims.current_step[0] == 12
    viewer.layers.remove("my notes")
    qtbot.wait(100)
    assert viewer.dims.current_step[0] == 12
    assert widget.state.image_layer.unique_id == frames.unique_id


def test_track_save_and_reopen_from_the_menu(short_demo, make_napari_viewer, qtbot, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, frame in enumerate(short_demo.frames):
        tifffile.imwrite(folder / f"IMG_{i + 1}.tif", np.asarray(frame, np.float32))
    viewer = make_napari_viewer()
    viewer.open(folder, plugin=PLUGIN)
    widget = _from_menu(viewer)
    widget.roi.start_picking()
    for corner in short_demo.corners:
        viewer.layers[ROI_LAYER].add(corner)
    _settled(widget, qtbot)
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=120000):
        widget.track.start()
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)
    assert widget.state.analysis_is_current()
    path = tmp_path / "p.json"
    with qtbot.waitSignal(widget.project.saved, timeout=60000):
        widget.project.save_to(path)
    qtbot.waitUntil(lambda: widget.project.worker is None, timeout=10000)
    assert (tmp_path / "p.results" / "done.json").exists(), widget.project.status.text()

    other = make_napari_viewer()
    reopened = _from_menu(other)
    failures = []
    reopened.project.failed.connect(failures.append)
    reopened.project.open_from(path)
    qtbot.waitUntil(lambda: reopened.project.worker is None, timeout=60000)
    assert failures == []
    qtbot.waitUntil(lambda: reopened.state.analysis is not None, timeout=30000)
    np.testing.assert_array_equal(
        reopened.state.analysis.positions, widget.state.analysis.positions
    )
