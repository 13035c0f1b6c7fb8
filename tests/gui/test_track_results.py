"""Steps 4 and 5: tracking in napari's thread worker, strain maps, plots and export."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from napari_paperstrain.engine import analyze
from napari_paperstrain.gui import AXIS_LABELS, TRACKED_LAYER, TRACKS_LAYER
from napari_paperstrain.gui._qt.results import STRAIN_LAYERS

pytestmark = pytest.mark.gui


def _track(widget, qtbot):
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=10000)
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=60000):
        worker = widget.track.start()
        assert worker is not None
        assert not widget.track.track_button.isEnabled()
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)
    return widget.state.analysis


def test_tracking_in_the_worker_equals_the_engine(tracking_widget, short_demo, qtbot):
    a = _track(tracking_widget, qtbot)
    viewer, state = tracking_widget.viewer, tracking_widget.state
    assert tracking_widget.track.bar.value() == len(short_demo.frames)
    assert tracking_widget.track.track_button.isEnabled()

    direct = analyze(short_demo.frames, state.corners, state.params, state.corrections)
    np.testing.assert_allclose(a.positions, direct.positions, rtol=1e-12, equal_nan=True)
    for got, want in [
        (a.strain.eps_x, direct.strain.eps_x),
        (a.strain.eps_y, direct.strain.eps_y),
        (a.strain.tensor["exy"], direct.strain.tensor["exy"]),
        (a.poisson, direct.poisson),
    ]:
        np.testing.assert_allclose(got, want, rtol=1e-12, equal_nan=True)
    assert a.fit.intercept == pytest.approx(direct.fit.intercept, rel=1e-12)

    markers = viewer.layers[TRACKED_LAYER]
    n_frames, n_rows, n_cols = a.valid.shape
    assert len(markers.data) == a.valid.sum() == n_frames * n_rows * n_cols  # clean demo
    assert markers.ndim == 3
    f, r, c = (markers.features[k].to_numpy() for k in ("frame", "grid_row", "grid_col"))
    np.testing.assert_array_equal(markers.data[:, 0], f)
    np.testing.assert_allclose(markers.data[:, 1:], a.positions[f, r, c])
    assert markers.features["valid"].all()
    # The subset correlation's figures, as markers.csv has them: none in frame 0 (the dot
    # template), and on the clean demo every later marker correlates (ZNCC >= 0.8) with
    # a std of a few thousandths of a pixel.
    zncc, sigma = markers.features["zncc"].to_numpy(), markers.features["sigma_px"].to_numpy()
    assert np.isnan(zncc[f == 0]).all() and np.isnan(sigma[f == 0]).all()
    np.testing.assert_allclose(zncc[f > 0], a.zncc[f, r, c][f > 0])
    assert (zncc[f > 0] >= 0.8).all() and (sigma[f > 0] < 0.05).all()
    assert len(viewer.layers[TRACKS_LAYER].data) == len(markers.data)

    # Strain maps: (F, R, C) with each node's value over its dot.
    for name in STRAIN_LAYERS:
        layer = viewer.layers[name]
        assert layer.data.shape == (n_frames, n_rows, n_cols)
        lo, hi = layer.contrast_limits
        assert lo == -hi and hi > 0
    eps_y = viewer.layers["eps_y"]
    for frame in (0, n_frames - 1):
        viewer.dims.set_current_step(0, frame)
        for node in [(0, 0), (7, 5), (n_rows - 1, n_cols - 1)]:
            world = eps_y.data_to_world([frame, *node])
            np.testing.assert_allclose(world[1:], a.positions[frame, node[0], node[1]], atol=0.5)
    assert tracking_widget.results.summary.text().startswith("nu0 = ")
    assert a.fit.intercept == pytest.approx(short_demo.poisson, abs=0.02)


def test_plots_follow_the_frame_and_export(tracking_widget, qtbot, tmp_path):
    a = _track(tracking_widget, qtbot)
    plots, viewer = tracking_widget.plots, tracking_widget.viewer
    viewer.dims.set_current_step(0, 5)
    assert plots.shown_frame == 5
    x, y = plots._prof_y.get_data()
    np.testing.assert_allclose(y, a.profile_y[5])
    np.testing.assert_allclose(x, a.profile_distance_mm)
    for suffix in ("png", "svg"):
        path = plots.save(tmp_path / f"figure.{suffix}")
        assert path.stat().st_size > 1000
    written = tracking_widget.results.export_results(tmp_path / "out")
    assert sorted(p.name for p in written.values()) == [
        "fields.npz",
        "markers.csv",
        "strain.csv",
        "summary.json",
    ]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["poisson_fit"]["nu0"] == pytest.approx(a.fit.intercept, rel=1e-12)
    with open(tmp_path / "out" / "markers.csv") as f:
        rows = list(csv.DictReader(f))
    last = [x for x in rows if x["frame"] == str(a.n_frames - 1)]
    got = np.array([[float(x["y_px"]), float(x["x_px"])] for x in last])
    np.testing.assert_allclose(got, a.positions[-1].reshape(-1, 2), rtol=1e-12)


def test_deleted_node_stays_deleted_after_retracking(tracking_widget, qtbot):
    qtbot.waitUntil(lambda: tracking_widget.state.first is not None, timeout=10000)
    tracking_widget.correct.apply_edits()  # nothing edited: no corrections
    grid = tracking_widget.correct.grid_layer()
    feats = grid.features
    k = int(np.flatnonzero((feats["grid_row"] == 4) & (feats["grid_col"] == 3))[0])
    grid.selected_data = {k}
    grid.remove_selected()
    first_run = _track(tracking_widget, qtbot)
    assert not first_run.valid[:, 4, 3].any()
    # Re-track with another strain base: the correction is kept and used again.
    tracking_widget.tune.base_m.setValue(3)
    second = _track(tracking_widget, qtbot)
    assert second.params.base_m == 3
    assert tracking_widget.state.corrections.deleted == ((4, 3),)
    assert second.corrections.deleted == ((4, 3),)
    # A deleted node is never tracked, in any frame; every other node is.
    assert not second.valid[:, 4, 3].any()
    assert second.valid.sum() == second.valid.size - second.n_frames


def test_cancel_stops_the_worker(tracking_widget, qtbot):
    qtbot.waitUntil(lambda: tracking_widget.state.first is not None, timeout=10000)
    track = tracking_widget.track
    worker = track.start()
    with qtbot.waitSignal(worker.finished, timeout=60000):
        track.cancel()
    assert track.worker is None and track.track_button.isEnabled()
    assert tracking_widget.state.analysis is None
    assert "cancelled" in track.status.text()


def test_tracking_a_folder_opened_by_the_reader(make_napari_viewer, short_demo, tmp_path, qtbot):
    """The whole flow on files: open the folder, click the corners, track, export."""
    import tifffile

    from napari_paperstrain.engine.io import open_sequence
    from napari_paperstrain.gui import ROI_LAYER
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    for i, frame in enumerate(short_demo.frames):
        tifffile.imwrite(tmp_path / f"IMG_{i + 1}.tif", frame)
    viewer = make_napari_viewer()
    viewer.open(tmp_path, plugin="napari-paperstrain")
    widget = PaperStrainWidget(viewer)
    widget.roi.start_picking()
    for corner in short_demo.corners[::-1]:
        viewer.layers[ROI_LAYER].add(corner)
    a = _track(widget, qtbot)
    direct = analyze(open_sequence(tmp_path), widget.state.corners, widget.state.params)
    np.testing.assert_allclose(a.strain.eps_y, direct.strain.eps_y, rtol=1e-12, equal_nan=True)
    written = widget.results.export_results(tmp_path / "results")
    header, first_row = written["markers"].read_text().splitlines()[:2]
    assert "IMG_1.tif" in first_row, (header, first_row)
    # Every layer names its axes, so napari's frame slider reads "frame", not "-3".
    assert viewer.dims.axis_labels == ("frame", "row", "col")
    labels = {layer.name: layer.axis_labels for layer in viewer.layers}
    assert labels == {layer.name: AXIS_LABELS[-layer.ndim :] for layer in viewer.layers}
    assert {TRACKED_LAYER, TRACKS_LAYER, ROI_LAYER, *STRAIN_LAYERS} <= set(labels)


def test_tracking_error_is_one_readable_line(tracking_widget, qtbot):
    qtbot.waitUntil(lambda: tracking_widget.state.first is not None, timeout=10000)
    roi = tracking_widget.viewer.layers["ROI corners"]
    moved = roi.data.copy()
    moved[0] += 0.5 * tracking_widget.tune.res.value()  # half a pitch: between four dots
    roi.data = moved
    worker = tracking_widget.track.start()
    with qtbot.waitSignal(worker.finished, timeout=30000):
        pass
    text = tracking_widget.track.status.text()
    assert text.startswith("Tracking failed: ROI ") and "is not on a dot" in text
    assert "\n" not in text
    assert tracking_widget.state.analysis is None


def test_a_poisson_fit_on_one_frame_warns_in_napari(tracking_widget, qtbot, monkeypatch):
    from napari_paperstrain.gui._qt import track as track_module

    warned = []
    monkeypatch.setattr(track_module, "show_warning", warned.append)
    tracking_widget.tune.fraction.setValue(0.99)  # only the last frame reaches it
    a = _track(tracking_widget, qtbot)
    assert len(a.fit.frames) == 1
    (fit,) = [w for w in warned if "Poisson fit" in w]
    assert fit.startswith("paperstrain: the Poisson fit rests on 1 frame")
    assert f"at frame {a.n_frames - 1})" in fit
    # And the demo paper's fibres across dots, on a line of their own.
    assert len(warned) == 2 and "crossed by a fibre" in warned[1]


def test_choosing_other_frames_takes_the_results_off_screen(tracking_widget, qtbot):
    a = _track(tracking_widget, qtbot)
    viewer, state = tracking_widget.viewer, tracking_widget.state
    assert a is not None and TRACKED_LAYER in viewer.layers
    other = viewer.add_image(np.zeros((3, 64, 64), np.float32), name="another test")
    state.set_image(other)
    assert state.analysis is None
    left = {x.name for x in viewer.layers}
    assert not left & {TRACKED_LAYER, TRACKS_LAYER, *STRAIN_LAYERS}
    assert tracking_widget.results.summary.text() == "No results yet: track the frames first."
    assert not tracking_widget.results.export_button.isEnabled()


def test_a_frame_that_lost_every_marker_is_a_warning(tracking_widget, qtbot, monkeypatch):
    from napari_paperstrain.gui._qt import track as track_module

    warned = []
    monkeypatch.setattr(track_module, "show_warning", warned.append)
    stack = tracking_widget.state.image_layer.data
    stack[3] = 0.8  # a blank frame: a flash, a hand in front of the lens
    a = _track(tracking_widget, qtbot)
    assert not a.valid[3].any() and a.valid[4].all()
    assert np.isnan(a.strain.mean_y[3]) and np.isnan(a.strain.mean_x[3])  # empty, not 0
    assert warned[0] == (
        "paperstrain: no marker was tracked in frame 3 of 7: its strains are empty; "
        "check those frames (focus, light, a jump) or the threshold"
    )
    assert len(warned) == 2 and "crossed by a fibre" in warned[1]  # the demo's fibres


def test_results_of_frames_closed_during_the_run_are_not_drawn(
    tracking_widget, qtbot, monkeypatch
):
    from napari_paperstrain.gui._qt import track as track_module

    viewer, state = tracking_widget.viewer, tracking_widget.state
    qtbot.waitUntil(lambda: state.first is not None, timeout=10000)
    warned = []
    monkeypatch.setattr(track_module, "show_warning", warned.append)
    worker = tracking_widget.track.start()
    viewer.layers.remove(state.image_layer)  # closed while it is being tracked
    with qtbot.waitSignal(worker.finished, timeout=60000):
        pass
    assert state.analysis is None and TRACKED_LAYER not in viewer.layers
    assert tracking_widget.track.status.text().startswith(
        "Tracking finished, but its frames were closed or replaced meanwhile"
    )
    assert len(warned) == 1
