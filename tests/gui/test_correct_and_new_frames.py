"""Corrections that land on dots, other frames that start afresh, and messages that name
the cause: the threshold, a strain too small to fit."""

from __future__ import annotations

import numpy as np
import pytest
from napari.utils.notifications import NotificationSeverity, notification_manager
from scipy import ndimage

from napari_paperstrain.gui import GRID_LAYER, ROI_LAYER, roi_layer_kwargs

pytestmark = pytest.mark.gui


@pytest.fixture
def notes():
    got: list = []
    notification_manager.notification_ready.connect(got.append)
    yield got
    notification_manager.notification_ready.disconnect(got.append)


def _messages(notes, severity=NotificationSeverity.ERROR) -> list[str]:
    return [n.message for n in notes if n.severity == severity]


def _settled(widget, qtbot):
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=30000)
    qtbot.waitUntil(lambda: not widget.tune.busy, timeout=30000)
    return widget.state.first


def _point_of(grid, node) -> int:
    feats = grid.features
    hit = (feats["grid_row"] == node[0]) & (feats["grid_col"] == node[1])
    return int(np.flatnonzero(hit)[0])


def _drag(grid, node, by) -> None:
    data = grid.data.copy()
    data[_point_of(grid, node), -2:] += by
    grid.data = data  # what napari's select tool emits at the end of a drag


def _track(widget, qtbot):
    _settled(widget, qtbot)
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=60000):
        assert widget.track.start() is not None
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)
    return widget.state.analysis


def test_a_dragged_grid_point_snaps_onto_its_dot(tracking_widget, short_demo, qtbot, notes):
    """Node (7, 4) dragged 3 px: it goes back on its dot, and the strains stay true."""
    first = _settled(tracking_widget, qtbot)
    state, grid = tracking_widget.state, tracking_widget.viewer.layers[GRID_LAYER]
    on_dot = first.assignment.positions[7, 4].copy()
    tracking_widget.correct.start_editing()
    _drag(grid, (7, 4), (0.0, 3.0))
    qtbot.waitUntil(lambda: not tracking_widget.tune.busy, timeout=10000)
    qtbot.wait(50)  # the redraw that puts the point back runs after napari's handler
    np.testing.assert_allclose(state.first.assignment.positions[7, 4], on_dot, atol=0.05)
    np.testing.assert_allclose(grid.data[_point_of(grid, (7, 4)), -2:], on_dot, atol=0.05)
    a = _track(tracking_widget, qtbot)
    # Truth -0.25 x 4 % = -1 % in the last frame; measured within 0.07 % of it (the
    # point left 3 px off its dot read -3.4 % and +3.5 % beside it).
    err = np.nanmax(np.abs(a.strain.eps_x[-1] - short_demo.true_strain_x[-1]))
    assert err < 2e-3, err
    assert _messages(notes) == []


def test_a_point_dropped_between_dots_is_put_back_with_the_reason(tracking_widget, qtbot, notes):
    first = _settled(tracking_widget, qtbot)
    state, grid = tracking_widget.state, tracking_widget.viewer.layers[GRID_LAYER]
    on_dot = first.assignment.positions[5, 5].copy()
    tracking_widget.correct.start_editing()
    # Half a pitch less 0.2 px: within the node's reach, but on the paper between two dots.
    _drag(grid, (5, 5), (0.0, 0.5 * first.pitch_px - 0.2))
    qtbot.wait(50)
    assert state.corrections.is_empty()
    np.testing.assert_allclose(grid.data[_point_of(grid, (5, 5)), -2:], on_dot, atol=1e-9)
    assert _messages(notes) == [
        f"grid point (5, 5) was dropped where no dot is within {0.4 * first.pitch_px:.1f} "
        "px; drag it onto its dot, or delete it"
    ]


def test_other_frames_start_from_their_own_estimates(tracking_widget, short_demo, qtbot):
    """A second sequence seen 1.25 times closer: RES is estimated again, not kept."""
    first = _settled(tracking_widget, qtbot)
    viewer, tune, roi = tracking_widget.viewer, tracking_widget.tune, tracking_widget.roi
    zoom = 1.25
    closer = np.stack([ndimage.zoom(f, zoom, order=1) for f in short_demo.frames[:3]])
    viewer.add_image(closer, name="closer", contrast_limits=[0, 1])
    roi.image_combo.setCurrentText("closer")
    assert tracking_widget.state.image_layer.name == "closer"
    # The old corners are the other frames' dots: gone, and the user told what to do.
    assert len(viewer.layers[ROI_LAYER].data) == 0
    assert "click their 4 corner dots" in roi.status.text()
    assert tune.res.value() == 0 and tune.threshold.value() == 0  # "auto"
    viewer.layers[ROI_LAYER].data = np.asarray(short_demo.corners) * zoom
    qtbot.waitUntil(
        lambda: (
            tracking_widget.state.first is not None
            and tracking_widget.state.first.image_shape == closer.shape[1:]
        ),
        timeout=30000,
    )
    # order=1 zoom maps px i to i * 1.25 + 0.125: RES within 1 % of 1.25 x.
    new = tracking_widget.state.first
    assert new.res_px_per_mm == pytest.approx(zoom * first.res_px_per_mm, rel=0.01)
    assert tune.res.value() == pytest.approx(new.res_px_per_mm, abs=1e-3)


def test_too_high_a_threshold_names_the_threshold(tracking_widget, qtbot, notes):
    _settled(tracking_widget, qtbot)
    tune = tracking_widget.tune
    tune.threshold.setValue(2.5 * tune.threshold.value())
    qtbot.waitUntil(lambda: "too high" in tune.status.text(), timeout=10000)
    assert tune.status.text().startswith("only ")
    assert tune.status.text().endswith('the threshold is too high; lower "Threshold"')
    assert [m for m in _messages(notes) if "not on a dot" in m] == []


def test_no_strain_gives_no_poisson_fit(make_napari_viewer, short_demo, qtbot, monkeypatch):
    """Five copies of one frame: no nu0 on screen, one warning saying why."""
    from napari_paperstrain.gui._qt import track as track_module
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    warned = []
    monkeypatch.setattr(track_module, "show_warning", warned.append)
    viewer = make_napari_viewer()
    viewer.add_image(np.stack([short_demo.frames[0]] * 5), name="still", contrast_limits=[0, 1])
    viewer.add_points(short_demo.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget)
    a = _track(widget, qtbot)
    assert np.isnan(a.fit.intercept)
    fits = [w for w in warned if "Poisson fit" in w]
    assert len(fits) == 1 and fits[0].startswith("paperstrain: no Poisson fit: the largest")
    summary = widget.results.summary.text()
    assert summary.startswith("no Poisson fit") and "nan" not in summary
    assert "nan" not in widget.track.status.text()


def test_closing_the_viewer_does_not_warn_of_dropped_corrections(
    make_napari_viewer, short_demo, qtbot, notes
):
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    viewer = make_napari_viewer()
    viewer.add_image(np.stack(short_demo.frames[:3]), name="demo", contrast_limits=[0, 1])
    viewer.add_points(short_demo.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget)
    _settled(widget, qtbot)
    grid = viewer.layers[GRID_LAYER]
    grid.selected_data = {_point_of(grid, (5, 6))}
    grid.remove_selected()
    assert widget.state.corrections.deleted == ((5, 6),)
    viewer.layers.clear()  # what closing the window does, layer by layer
    assert widget.state.corrections.is_empty()
    assert _messages(notes, NotificationSeverity.WARNING) == []


def test_results_of_other_inputs_are_marked_and_a_new_base_recomputed(tracking_widget, qtbot):
    from napari_paperstrain.engine import measure

    a = _track(tracking_widget, qtbot)
    results, tune, state = tracking_widget.results, tracking_widget.tune, tracking_widget.state
    viewer, plots = tracking_widget.viewer, tracking_widget.plots
    overlay = viewer.canvas.overlays["text"]
    assert results.stale.isHidden() and not overlay.visible
    tune.base_m.setValue(3)
    qtbot.waitUntil(lambda: state.params.base_m == 3, timeout=10000)
    line = "Results out of date: Base m changed since the run; Recompute strains (no tracking)"
    assert results.stale.text() == line and not results.stale.isHidden()
    assert overlay.visible and overlay.text == line
    assert plots.figure.get_suptitle() == line
    assert not results.recompute_button.isHidden()
    results.recompute_button.click()
    new = state.analysis
    assert new is not a and new.params.base_m == 3
    want = measure(a.tracks, base_m=3)
    np.testing.assert_allclose(new.strain.eps_y, want.strain.eps_y, rtol=1e-12, equal_nan=True)
    assert results.stale.isHidden() and not overlay.visible
    assert plots.figure.get_suptitle() == ""
    assert state.analysis_is_current()
    # A correction moves tracked dots: only tracking again brings the results up to date.
    grid = viewer.layers[GRID_LAYER]
    grid.selected_data = {_point_of(grid, (5, 6))}
    grid.remove_selected()
    assert results.stale.text() == (
        "Results out of date: corrections changed since the run; Track again"
    )
    assert results.recompute_button.isHidden()


def test_export_follows_the_command_lines_rules_for_a_results_folder(
    tracking_widget, qtbot, tmp_path, monkeypatch, notes
):
    from qtpy.QtWidgets import QFileDialog, QMessageBox

    _track(tracking_widget, qtbot)
    results = tracking_widget.results
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "IMG_1.tif").write_bytes(b"the user's frame")
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", lambda *a, **k: str(frames))
    results.export_button.click()
    assert sorted(p.name for p in frames.iterdir()) == ["IMG_1.tif"]  # nothing written
    (error,) = _messages(notes)
    assert error.startswith(f"Export failed: results folder {frames} holds other files")
    out = tmp_path / "results"
    first = results.export_results(out)
    assert sorted(p.name for p in first.values()) == [
        "fields.npz",
        "markers.csv",
        "strain.csv",
        "summary.json",
    ]
    assert all(p.parent == out and p.is_file() for p in first.values())
    # A second export into it asks first: "No" leaves the results as they were.
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", lambda *a, **k: str(out))
    stamp = (out / "summary.json").stat().st_mtime_ns
    asked = []

    def answer(reply):
        def question(*args, **kwargs):
            asked.append(args[2])
            return reply

        return question

    monkeypatch.setattr(QMessageBox, "question", answer(QMessageBox.StandardButton.No))
    results.export_button.click()
    assert asked == [f"{out} holds results already. Replace them?"]
    assert (out / "summary.json").stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="holds results already"):
        results.export_results(out)
    monkeypatch.setattr(QMessageBox, "question", answer(QMessageBox.StandardButton.Yes))
    results.export_button.click()
    assert len(asked) == 2 and (out / "summary.json").stat().st_mtime_ns != stamp
    assert len(_messages(notes)) == 1  # only the refused frames folder


def test_geometry_warnings_name_the_controls_and_the_units():
    from napari_paperstrain.engine import Parameters
    from napari_paperstrain.gui._qt.geometry import format_report

    report = {
        "residual_px": 0.1,
        "residual_max_px": 0.2,
        "tilt_deg": {"total": 6.0, "about_x": 6.0, "about_y": 0.0},
        "focal_px": 1000.0,
        "focal_estimated": True,
        "distortion_estimated": True,
        "distortion_px": 1.5,
        "pitch_uniformity": 0.001,
        "missing_nodes": 0,
        # Two of the engine's own lines (engine.geometry quality_report).
        "warnings": [
            "the optical axis is 6.0 deg from the sample normal (limit 2): with one scale "
            "(eq. 4) a 1 mm motion of the sample shows as ~100 microstrain; map markers "
            "with the grid homography",
            "the grid departs from a projective square grid by 0.300 px RMS: lens "
            "distortion (~1.5 px at the image corner, a 1 mm motion shows as ~50 "
            "microstrain) or a sample that is not flat; correct the lens with "
            "estimate_distortion",
        ],
    }
    text = format_report(report, Parameters())
    assert "(limit 2 deg)" in text and 'choose "Grid homography" as the Geometry' in text
    assert 'tick "Correct lens distortion"' in text and "estimate_distortion" not in text


def test_the_corners_layer_leaves_add_mode_at_the_fourth_corner(tracking_widget, qtbot):
    roi = tracking_widget.roi
    layer = tracking_widget.viewer.layers[ROI_LAYER]
    corners = layer.data.copy()
    roi.clear()
    roi.start_picking()
    assert layer.mode == "add"
    for k, corner in enumerate(corners):
        layer.add(corner)
        qtbot.wait(20)
        assert layer.mode == ("add" if k < 3 else "select"), k


def test_open_frames_opens_a_folder_and_a_broken_one_is_one_line(
    tracking_widget, demo_folder, shared_data, qtbot, notes
):
    from napari.utils.notifications import ErrorNotification

    roi, viewer = tracking_widget.roi, tracking_widget.viewer
    roi.open_frames.folder.value = demo_folder
    roi.open_frames()
    layer = viewer.layers[demo_folder.name]
    assert layer.data.shape[0] == len(list(demo_folder.glob("*.tif")))
    assert tracking_widget.state.image_layer is layer  # chosen as the frames
    n_layers = len(viewer.layers)
    broken = shared_data / "raw" / "broken"
    roi.open_frames.folder.value = broken
    roi.open_frames()
    assert len(viewer.layers) == n_layers
    errors = [n for n in notes if n.severity == NotificationSeverity.ERROR]
    assert len(errors) == 1 and not isinstance(errors[0], ErrorNotification)  # no traceback
    assert errors[0].message.startswith("paperstrain: cannot open the frames: ")
    assert "\n" not in errors[0].message


def test_a_frame_step_after_tracking_moves_only_what_is_shown(tracking_widget, qtbot):
    from napari_paperstrain.gui import MAXIMA_LAYER

    _track(tracking_widget, qtbot)
    viewer, tune = tracking_widget.viewer, tracking_widget.tune
    maxima = viewer.layers[MAXIMA_LAYER]
    assert not maxima.visible  # the tracked markers show what was found
    hidden, shown = viewer.layers["eps_x"], viewer.layers["eps_y"]
    assert not hidden.visible and shown.visible
    before = hidden.affine.affine_matrix.copy()
    viewer.dims.set_current_step(0, 6)
    assert not tune.busy  # no detection for a hidden preview
    assert not np.allclose(shown.affine.affine_matrix, before)  # the grid stretched
    np.testing.assert_array_equal(hidden.affine.affine_matrix, before)
    hidden.visible = True  # shown: it joins the frame
    np.testing.assert_allclose(hidden.affine.affine_matrix, shown.affine.affine_matrix)
    maxima.visible = True  # and the preview gives this frame's maxima
    qtbot.waitUntil(lambda: not tune.busy, timeout=10000)
    assert len(maxima.data) and np.all(maxima.data[:, 0] == 6)


def test_a_damaged_frame_is_one_warning_not_a_warning_and_an_error(
    make_napari_viewer, short_demo, notes, qtbot, tmp_path
):
    import tifffile

    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    folder = tmp_path / "frames"
    folder.mkdir()
    for i, frame in enumerate(short_demo.frames):
        tifffile.imwrite(folder / f"IMG_{i + 1}.tif", np.asarray(frame, np.float32))
    bad = 2
    (folder / f"IMG_{bad + 1}.tif").write_bytes(b"not a tiff" * 100)
    viewer = make_napari_viewer()
    viewer.open(folder, plugin="napari-paperstrain")
    viewer.dims.set_current_step(0, 0)
    viewer.add_points(short_demo.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget)
    _settled(widget, qtbot)
    viewer.dims.set_current_step(0, bad)  # napari shows it blank, and warns
    qtbot.waitUntil(lambda: "not a readable image" in widget.tune.status.text(), timeout=30000)
    assert widget.tune.status.text().startswith(f"IMG_{bad + 1}.tif: not a readable image")
    assert _messages(notes) == []
    warnings = _messages(notes, NotificationSeverity.WARNING)
    assert len(warnings) == 1 and warnings[0].endswith(
        f"(frame {bad} is shown blank; tracking stops at it)"
    )
    assert widget.state.first is not None  # the frame-0 grid still stands
