"""Every step of the plugin on camera RAW files, against the command line on the same files.

The RAW photos in ``../shared/data/raw`` hold no dot grid, so the workflow runs on a
generated tensile test written as Bayer DNGs (:func:`~napari_paperstrain.engine.synth._raw.
write_dng`): LibRaw demosaics them exactly as it would a camera's. The real Canon CRW
then shows that a folder of real RAW files opens as a lazy stack, and that the ROI step
says in one line that there is no grid on it, instead of a traceback.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import dask.array as da
import numpy as np
import pytest
from napari.utils.notifications import NotificationSeverity, notification_manager

from napari_paperstrain.cli import main
from napari_paperstrain.engine.grid import order_corners
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.engine.synth import demo_sequence, write_dng
from napari_paperstrain.gui import (
    GRID_LAYER,
    MAXIMA_LAYER,
    ROI_LAYER,
    ROI_SHAPE_LAYER,
    TRACKED_LAYER,
)
from napari_paperstrain.gui._qt.results import STRAIN_LAYERS

pytestmark = pytest.mark.gui

CRW = "RAW_CANON_D30_SRGB.CRW"
DELETED, ADDED = (4, 3), (7, 5)  # the node deleted for good; the one deleted, then added


@pytest.fixture(scope="module")
def dng_test(tmp_path_factory):
    """A 6-frame generated tensile test (0 to 4 %, 420 x 360 px) as a folder of DNGs."""
    seq = demo_sequence(n_frames=6)
    folder = tmp_path_factory.mktemp("dng") / "tensile"
    folder.mkdir()
    for i, frame in enumerate(seq.frames):
        write_dng(folder / f"IMG_{i + 1}.DNG", frame)  # upper case, as cameras name them
    return seq, folder


def _dock(viewer):
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    return widget


def _idle(widget, qtbot) -> None:
    qtbot.waitUntil(lambda: widget.state.first is not None and not widget.tune.busy, timeout=20000)


def _track(widget, qtbot):
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=60000):
        widget.track.track_button.click()
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)
    return widget.state.analysis


def _cli_analyze(folder: Path, state, out: Path) -> Path:
    """``paperstrain analyze`` with the GUI's ROI and parameters (repr: every digit)."""
    p = state.params
    roi = ",".join(repr(float(v)) for v in state.corners.ravel())
    args = ["analyze", str(folder), "--roi", roi, "--res", repr(p.res_px_per_mm)]
    args += ["--pitch-mm", repr(p.pitch_mm), "--dot-mm", repr(p.dot_mm)]
    args += ["--threshold", repr(p.threshold), "--base-m", str(p.base_m)]
    args += ["--min-strain-fraction", repr(p.min_strain_fraction), "--out", str(out), "--quiet"]
    assert main(args) == 0
    return out


def _assert_gui_equals_cli(widget, cli_out: Path, gui_out: Path) -> None:
    """The GUI's analysis and exported files equal the CLI's, bit for bit."""
    a = widget.state.analysis
    widget.results.export_results(gui_out)
    for name in ("strain.csv", "markers.csv"):
        assert (gui_out / name).read_bytes() == (cli_out / name).read_bytes(), name
    with np.load(cli_out / "fields.npz") as cli:
        for key, got in [
            ("eps_x", a.strain.eps_x),
            ("eps_y", a.strain.eps_y),
            ("exy", a.strain.tensor["exy"]),
            ("positions_px", a.positions),
            ("valid", a.valid),
        ]:
            np.testing.assert_array_equal(cli[key], got, err_msg=key)
    # The strain maps on screen are those values too.
    viewer = widget.viewer
    np.testing.assert_array_equal(viewer.layers["eps_y"].data, a.strain.eps_y)
    np.testing.assert_array_equal(viewer.layers["eps_x"].data, a.strain.eps_x)
    summary = json.loads((cli_out / "summary.json").read_text())
    assert summary["poisson_fit"]["nu0"] == a.fit.intercept


def test_dng_sequence_every_step_through_the_widgets_equals_the_cli(
    make_napari_viewer, dng_test, qtbot, tmp_path
):
    seq, folder = dng_test
    viewer = make_napari_viewer()

    # 1. Open: the folder, as dropped onto the window, through the plugin's reader.
    (layer,) = viewer.open(folder, plugin="napari-paperstrain")
    assert isinstance(layer.data, da.Array) and layer.data.shape == (6, 420, 360)
    frame0 = read_frame(folder / "IMG_1.DNG", "auto")  # the route analyze takes: balanced
    assert layer.contrast_limits == [float(frame0.min()), float(frame0.max())]
    widget = _dock(viewer)
    state = widget.state
    assert state.image_layer is layer and viewer.dims.current_step[0] == 0

    # 2. ROI: press "Click corners" and click the four corner dots, in no order, a little off.
    widget.roi.pick_button.click()
    corners_layer = viewer.layers[ROI_LAYER]
    assert corners_layer.mode == "add"
    clicks = seq.corners[[2, 0, 3, 1]] + [(0.6, -0.4), (-0.5, 0.3), (0.2, 0.7), (-0.3, -0.6)]
    for point in clicks:
        corners_layer.add(point)
    np.testing.assert_allclose(state.corners, order_corners(clicks))
    np.testing.assert_allclose(viewer.layers[ROI_SHAPE_LAYER].data[0], state.corners)

    # 3. Tune: the estimates arrive; a slider move previews the maxima of the frame shown.
    _idle(widget, qtbot)
    tune = widget.tune
    assert tune.res.value() == pytest.approx(seq.res_px_per_mm, rel=0.02)
    n_auto = tune.n_maxima
    tune.slider.setValue(round(0.9 * tune.slider.value()))
    qtbot.waitUntil(lambda: not tune.busy and state.params.threshold == tune.threshold.value())
    _idle(widget, qtbot)
    assert len(viewer.layers[MAXIMA_LAYER].data) == tune.n_maxima >= n_auto >= 15 * 12
    n_nodes = 15 * 12
    assert state.first.assignment.valid.shape == (15, 12)
    assert len(viewer.layers[GRID_LAYER].data) == n_nodes

    # 4. Track, then the CLI on the same DNG folder with the same ROI and parameters.
    first_run = _track(widget, qtbot)
    assert first_run.valid.all()
    markers = viewer.layers[TRACKED_LAYER]
    assert len(markers.data) == 6 * n_nodes
    _assert_gui_equals_cli(widget, _cli_analyze(folder, state, tmp_path / "cli1"), tmp_path / "g1")

    # 5. Correct on frame 0: delete two points, then add one back by its empty node.
    widget.correct.edit_button.click()
    grid = viewer.layers[GRID_LAYER]
    assert viewer.layers.selection.active is grid and viewer.dims.current_step[0] == 0
    for node in (DELETED, ADDED):
        feats = grid.features
        k = np.flatnonzero((feats["grid_row"] == node[0]) & (feats["grid_col"] == node[1]))
        grid.selected_data = {int(k[0])}
        grid.remove_selected()
        qtbot.waitUntil(lambda n=node: not state.first.assignment.valid[n], timeout=10000)
    y, x = first_run.positions[0][ADDED]
    grid.add([0.0, y + 1.2, x - 0.8])
    qtbot.waitUntil(lambda: state.first.assignment.valid[ADDED], timeout=10000)
    corrections = state.corrections
    assert corrections.deleted == (DELETED,)
    assert [f[:2] for f in corrections.forced] == [ADDED]
    assert len(grid.data) == n_nodes - 1

    # Track again: the corrections are used; the CLI's run of the saved project agrees.
    second = _track(widget, qtbot)
    assert second.corrections == corrections
    assert not second.valid[(slice(None), *DELETED)].any() and second.valid[:, 7, 5].all()
    assert len(markers.data) == 6 * (n_nodes - 1) == second.valid.sum()
    project = tmp_path / "test.json"
    with qtbot.waitSignal(widget.project.saved, timeout=30000):
        assert widget.project.save_to(project) is not None
    qtbot.waitUntil(lambda: widget.project.worker is None, timeout=10000)
    assert main(["run", str(project), "--out", str(tmp_path / "cli2"), "--quiet"]) == 0
    _assert_gui_equals_cli(widget, tmp_path / "cli2", tmp_path / "g2")

    # Re-track with another strain base: the corrections are kept and used again.
    tune.base_m.setValue(3)
    third = _track(widget, qtbot)
    assert third.params.base_m == 3 and state.corrections == corrections
    assert third.corrections == corrections
    assert not third.valid[(slice(None), *DELETED)].any() and third.valid[:, 7, 5].all()
    np.testing.assert_array_equal(third.positions, second.positions)  # same dots, same places

    # 6. Results: strain maps per frame, and the plots following the frame slider.
    for name in STRAIN_LAYERS:
        assert viewer.layers[name].data.shape == (6, 15, 12)
    viewer.dims.set_current_step(0, 4)
    plots = widget.plots
    assert plots.shown_frame == 4
    np.testing.assert_allclose(plots._prof_y.get_data()[1], third.profile_y[4])
    assert plots.save(tmp_path / "figure.png").stat().st_size > 1000
    # Measured |nu0 - 0.25| 0.00073 with the default subset correlation (0.00008 with the
    # dot template, --refine dots) on these generated DNG frames; 2x margin.
    assert third.fit.intercept == pytest.approx(seq.poisson, abs=0.0015)


def _crw_copies(shared_data: Path, folder: Path, n: int) -> Path:
    source = shared_data / "raw" / CRW
    assert source.is_file(), f"the real Canon CRW {source} is missing from the shared data"
    folder.mkdir()
    for i in range(n):
        shutil.copy(source, folder / f"crw_{i + 1}.CRW")
    return source


def test_real_crw_folder_opens_lazily_and_the_roi_step_says_no_grid(
    shared_data, make_napari_viewer, qtbot, tmp_path
):
    # shared_data first: its skip must come before napari's viewer fixture is set up,
    # whose teardown needs the call phase to have run.
    from napari_paperstrain.gui import cache_of

    folder = tmp_path / "crw"
    source = _crw_copies(shared_data, folder, 4)
    expected = read_frame(source, "auto")
    viewer = make_napari_viewer()
    (layer,) = viewer.open(folder, plugin="napari-paperstrain")
    assert isinstance(layer.data, da.Array) and layer.data.shape == (4, *expected.shape)
    assert layer.contrast_limits == [float(expected.min()), float(expected.max())]
    # Lazy: napari showed its middle frame, and the widget frame 0; the others wait.
    cache = cache_of(layer.data)
    assert cache is not None and cache.stats.on_demand <= 1

    notes = []
    notification_manager.notification_ready.connect(notes.append)
    try:
        widget = _dock(viewer)
        widget.roi.propose_button.click()
        qtbot.waitUntil(lambda: widget.roi.propose_button.isEnabled(), timeout=30000)
        # Corners clicked anyway, on a photo with no dots: the preview says why, once.
        widget.roi.pick_button.click()
        for point in [(600, 900), (600, 1200), (900, 1200), (900, 900)]:
            viewer.layers[ROI_LAYER].add(point)
        qtbot.waitUntil(lambda: not widget.tune.busy and len(notes) >= 2, timeout=30000)
    finally:
        notification_manager.notification_ready.disconnect(notes.append)
    assert widget.state.first is None and widget.state.analysis is None
    messages = [note.message for note in notes]
    assert all(note.severity == NotificationSeverity.ERROR for note in notes), messages
    assert all("\n" not in text and "Traceback" not in text for text in messages), messages
    assert messages[0].startswith("Propose ROI: no grid"), messages
    assert "\n" not in widget.roi.status.text() and "\n" not in widget.tune.status.text()
    assert widget.tune.status.text() in messages[1:]
