"""Projects in napari: save the analysis on screen, rerun it headless, open it again.

The frames are a generated tensile test written as 16-bit TIFFs, opened with the plugin's
reader as a user would; every step is driven through the real widgets and layers.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _project_widget import open_widget, save

from _frames import write_tiffs
from _results import assert_same_results
from napari_paperstrain.cli import main
from napari_paperstrain.gui import (
    FRAME_PATHS_KEY,
    GRID_LAYER,
    ROI_LAYER,
    ROI_SHAPE_LAYER,
    TRACKED_LAYER,
    TRACKS_LAYER,
    roi_layer_kwargs,
)
from napari_paperstrain.gui._qt import project as project_widget
from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget
from napari_paperstrain.gui._qt.correct import EMPTY_LAYER
from napari_paperstrain.gui._qt.results import STRAIN_LAYERS
from napari_paperstrain.project import load_project, results_current, results_dir

pytestmark = pytest.mark.gui


@pytest.fixture
def frames(short_demo, tmp_path) -> Path:
    """The 7-frame demo as a camera would store it, in ``lab/frames``."""
    return write_tiffs(short_demo.frames, tmp_path / "lab" / "frames", "IMG_{:02d}.tif")


def _click_corners(widget: PaperStrainWidget, corners: np.ndarray, qtbot) -> None:
    widget.roi.start_picking()
    layer = widget.viewer.layers[ROI_LAYER]
    with qtbot.waitSignal(widget.state.first_changed, timeout=20000):
        for k in (2, 0, 3, 1):  # in no particular order, as a user might
            layer.add(corners[k])
    assert widget.state.first is not None


def _node(grid, row: int, col: int) -> int:
    feats = grid.features
    return int(np.flatnonzero((feats["grid_row"] == row) & (feats["grid_col"] == col))[0])


def _correct(widget: PaperStrainWidget, qtbot) -> None:
    """Delete node (5, 6), and delete nodes (2, 3) and (8, 8) and add their dots back.

    A point dragged or added is snapped onto the dot under it: dragged beside its own
    dot it goes back (no correction), so the hand-placed nodes are added ones.
    """
    state, grid = widget.state, widget.viewer.layers[GRID_LAYER]
    widget.correct.start_editing()
    with qtbot.waitSignal(state.first_changed, timeout=10000):
        grid.selected_data = {_node(grid, 5, 6)}
        grid.remove_selected()
    on_dot = {}
    for node, click in (((2, 3), (1.0, -0.8)), ((8, 8), (1.2, -0.9))):
        y, x = on_dot[node] = state.first.assignment.positions[node].copy()
        with qtbot.waitSignal(state.first_changed, timeout=10000):
            grid.selected_data = {_node(grid, *node)}
            grid.remove_selected()
        with qtbot.waitSignal(state.first_changed, timeout=10000):
            grid.add([0.0, y + click[0], x + click[1]])
    c = state.corrections
    assert c.deleted == ((5, 6),)
    assert [f[:2] for f in c.forced] == [(2, 3), (8, 8)]
    # Stored where the dot is (the demo's dots are found within 0.05 px by the preview).
    for (_, _, y, x), node in zip(c.forced, on_dot, strict=True):
        assert (y, x) == pytest.approx(tuple(on_dot[node]), abs=0.05)
    assert not state.first.assignment.valid[5, 6] and state.first.assignment.valid[8, 8]


def _track(widget: PaperStrainWidget, qtbot):
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=120000):
        assert widget.track.start() is not None
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)
    return widget.state.analysis


def _open(widget: PaperStrainWidget, path: Path, qtbot) -> float:
    t0 = time.perf_counter()
    with qtbot.waitSignal(widget.project.opened, timeout=60000):
        assert widget.project.open_from(path) is not None
    qtbot.waitUntil(lambda: widget.project.worker is None, timeout=10000)
    # The frame-0 grid of the corrections comes from the preview, in its own worker.
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=20000)
    return time.perf_counter() - t0


def _assert_same_points(a, b) -> None:
    np.testing.assert_array_equal(a.data, b.data)
    pd.testing.assert_frame_equal(a.features, b.features)
    np.testing.assert_array_equal(a.face_color, b.face_color)
    np.testing.assert_array_equal(a.border_color, b.border_color)


def test_gui_project_reruns_headless_and_reopens_exactly(
    make_napari_viewer, short_demo, frames, qtbot, tmp_path
):
    gui = open_widget(make_napari_viewer, frames)
    _click_corners(gui, short_demo.corners, qtbot)
    _correct(gui, qtbot)
    analysis = _track(gui, qtbot)
    assert not analysis.valid[:, 5, 6].any() and analysis.valid[0, 8, 8]
    path = tmp_path / "lab" / "test.json"
    t_save = save(gui, path, qtbot)
    saved = json.loads(path.read_text())
    assert [f["path"] for f in saved["frames"]][:2] == ["frames/IMG_01.tif", "frames/IMG_02.tif"]
    assert saved["corrections"]["deleted"] == [[5, 6]]
    assert [f[:2] for f in saved["corrections"]["forced"]] == [[2, 3], [8, 8]]
    assert load_project(path).parameters() == gui.state.params == gui.tune.parameters()
    assert results_current(path)  # what the GUI wrote is what a batch would skip
    assert "results in test.results" in gui.project.status.text()

    # paperstrain run on the saved file: the very results the GUI wrote.
    assert main(["run", str(path), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    assert_same_results(results_dir(path), tmp_path / "cli")
    with np.load(tmp_path / "cli" / "fields.npz") as cli:
        np.testing.assert_array_equal(cli["eps_y"], analysis.strain.eps_y)
        np.testing.assert_array_equal(cli["positions_px"], analysis.positions)

    # Open it in a new viewer: the same frames, ROI, parameters, corrections and layers.
    again = open_widget(make_napari_viewer)
    t_open = _open(again, path, qtbot)
    print(f"save {t_save:.2f} s, open {t_open:.2f} s ({len(short_demo.frames)} frames)")
    one, two = gui.viewer.layers, again.viewer.layers
    image = again.state.image_layer
    assert image.metadata[FRAME_PATHS_KEY] == gui.state.image_layer.metadata[FRAME_PATHS_KEY]
    np.testing.assert_array_equal(np.asarray(image.data), np.asarray(gui.state.image_layer.data))
    np.testing.assert_array_equal(again.state.corners, gui.state.corners)
    np.testing.assert_array_equal(two[ROI_SHAPE_LAYER].data[0], one[ROI_SHAPE_LAYER].data[0])
    assert again.tune.parameters() == again.state.params == gui.state.params
    assert again.state.corrections == gui.state.corrections
    assert "1 node(s) deleted, 2 placed by hand" in again.correct.status.text()
    for name in (GRID_LAYER, EMPTY_LAYER, TRACKED_LAYER):
        _assert_same_points(two[name], one[name])
    np.testing.assert_array_equal(two[TRACKS_LAYER].data, one[TRACKS_LAYER].data)
    for name in STRAIN_LAYERS:
        np.testing.assert_array_equal(two[name].data, one[name].data)
        np.testing.assert_array_equal(
            two[name].affine.affine_matrix, one[name].affine.affine_matrix
        )
        assert two[name].contrast_limits == one[name].contrast_limits
    assert again.results.summary.text() == gui.results.summary.text()
    assert again.state.analysis_is_current()

    # Saved again from the reopened viewer: the results are current, so they are written.
    copy = tmp_path / "lab" / "copy.json"
    save(again, copy, qtbot)
    assert_same_results(results_dir(copy), results_dir(path))
    assert load_project(copy).frames == load_project(path).frames  # not re-hashed, same

    # A results folder that holds other files is never replaced; the project is saved.
    blocked = tmp_path / "lab" / "blocked.json"
    results_dir(blocked).mkdir()
    (results_dir(blocked) / "notes.txt").write_text("mine")
    with qtbot.waitSignal(again.project.failed, timeout=60000) as failure:
        again.project.save_to(blocked)
    assert "project blocked.json saved, but not its results" in failure.args[0]
    assert "holds other files" in failure.args[0] and blocked.is_file()
    assert os.listdir(results_dir(blocked)) == ["notes.txt"]
    qtbot.waitUntil(lambda: again.project.worker is None, timeout=10000)

    # A change after tracking: the project is saved, the out-of-date results are not.
    again.tune.base_m.setValue(3)
    save(again, tmp_path / "lab" / "changed.json", qtbot)
    assert not results_dir(tmp_path / "lab" / "changed.json").exists()
    assert "inputs changed since tracking" in again.project.status.text()


def test_a_project_without_results_moves_and_bad_ones_are_reported(
    make_napari_viewer, short_demo, frames, qtbot, tmp_path, monkeypatch
):
    # Frames that are not files (an array) cannot be saved as a project.
    array = open_widget(make_napari_viewer)
    array.viewer.add_image(np.stack(short_demo.frames), name="array", contrast_limits=[0, 1])
    array.viewer.add_points(short_demo.corners, name=ROI_LAYER, **roi_layer_kwargs())
    with qtbot.waitSignal(array.project.failed, timeout=10000) as blocker:
        assert array.project.save_to(tmp_path / "array.json") is None
    assert "not files read by this plugin" in blocker.args[0]
    assert not (tmp_path / "array.json").exists()

    # Saved before tracking: frames, ROI, parameters and corrections, no results.
    gui = open_widget(make_napari_viewer, frames)
    _click_corners(gui, short_demo.corners, qtbot)
    with qtbot.waitSignal(gui.state.first_changed, timeout=10000):
        gui.tune.base_m.setValue(3)
    save(gui, tmp_path / "lab" / "test.json", qtbot)
    assert not results_dir(tmp_path / "lab" / "test.json").exists()
    assert "no results yet" in gui.project.status.text()

    moved = Path(shutil.move(tmp_path / "lab", tmp_path / "elsewhere" / "lab"))
    again = open_widget(make_napari_viewer)
    _open(again, moved / "test.json", qtbot)
    paths = again.state.image_layer.metadata[FRAME_PATHS_KEY]
    assert paths[0] == str(moved / "frames" / "IMG_01.tif")
    np.testing.assert_array_equal(again.state.corners, gui.state.corners)
    assert again.state.params == gui.state.params and again.state.params.base_m == 3
    assert again.state.analysis is None and TRACKED_LAYER not in again.viewer.layers
    np.testing.assert_array_equal(
        again.viewer.layers[GRID_LAYER].data, gui.viewer.layers[GRID_LAYER].data
    )

    # A changed frame (same size, other content): the project opens, with one warning.
    warned: list[str] = []
    monkeypatch.setattr(project_widget, "show_warning", warned.append)
    changed = moved / "frames" / "IMG_02.tif"
    data = bytearray(changed.read_bytes())
    data[-1] ^= 1
    changed.write_bytes(bytes(data))
    _open(open_widget(make_napari_viewer), moved / "test.json", qtbot)
    assert len(warned) == 1 and len(warned[0].splitlines()) == 1
    assert "IMG_02.tif" in warned[0] and "changed" in warned[0]

    # A missing frame: one line naming it, and nothing added to the viewer.
    (moved / "frames" / "IMG_03.tif").unlink()
    third = open_widget(make_napari_viewer)
    with qtbot.waitSignal(third.project.failed, timeout=10000) as blocker:
        third.project.open_from(moved / "test.json")
    message = blocker.args[0]
    assert len(message.splitlines()) == 1
    assert "frame IMG_03.tif listed in test.json not found" in message
    assert len(third.viewer.layers) == 0


def test_display_settings_come_back_with_the_project(
    make_napari_viewer, short_demo, frames, qtbot, tmp_path
):
    """The frame on screen and the layers' looks are saved, and do not stale the results."""
    gui = open_widget(make_napari_viewer, frames)
    _click_corners(gui, short_demo.corners, qtbot)
    qtbot.waitUntil(lambda: gui.state.first is not None, timeout=20000)
    _track(gui, qtbot)
    viewer = gui.viewer
    strain = next(layer.name for layer in viewer.layers if layer.name.endswith("eps_y"))
    viewer.layers[strain].colormap = "viridis"
    viewer.layers[strain].opacity = 0.35
    viewer.layers[strain].contrast_limits = [-0.01, 0.05]
    viewer.layers[TRACKED_LAYER].visible = False
    viewer.dims.set_current_step(0, 4)
    path = tmp_path / "lab" / "looks.json"
    save(gui, path, qtbot)
    view = load_project(path).view
    assert view.current_frame == 4 and view.layers[TRACKED_LAYER].visible is False
    assert view.layers[strain].colormap == "viridis" and view.layers[strain].opacity == 0.35
    assert results_current(path)
    # Another look, saved again: the results stay current (display settings are no input).
    viewer.layers[strain].opacity = 0.8
    save(gui, path, qtbot)
    assert results_current(path) and load_project(path).view.layers[strain].opacity == 0.8

    again = open_widget(make_napari_viewer)
    _open(again, path, qtbot)
    layers = again.viewer.layers
    assert again.viewer.dims.current_step[0] == 4
    assert layers[strain].colormap.name == "viridis" and layers[strain].opacity == 0.8
    np.testing.assert_allclose(layers[strain].contrast_limits, [-0.01, 0.05])
    assert layers[TRACKED_LAYER].visible is False
