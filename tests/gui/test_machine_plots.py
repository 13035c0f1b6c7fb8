"""The machine plots dock: the sync and force-strain curves of the plates applied in napari.

A generated rig test (held, then 1 % strain at 0.0125 mm/s) between two plates, seen by a
drifting camera, and a plain-CSV machine log whose clock runs 1.37 s ahead of the images,
as in tests/cli/test_cli_machine.py. The plates and the log are applied through the analysis
dock; the plotted data are compared with the engine's.
"""

from __future__ import annotations

import numpy as np
import pytest

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.engine.io import read_machine_log
from napari_paperstrain.engine.rig import force_at, machine_at, run_rig
from napari_paperstrain.engine.strain import NodeChoice, local_curves, max_strain_node
from napari_paperstrain.gui import TRACKED_LAYER, AnalysisState
from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget
from napari_paperstrain.gui._qt.machine_plots import MachinePlotsWidget
from napari_paperstrain.gui._qt.plates import FIXED_LAYER, MOVING_LAYER

pytestmark = pytest.mark.gui

DT, INTERVAL, START = 1.37, 1.0, 3.0  # s: shift, frame interval, machine time of the start
SPEED, STIFFNESS = 0.0125, 900.0  # mm/s of crosshead, N per mm
WIDTH, THICKNESS = 15.0, 0.1  # mm


@pytest.fixture(scope="module")
def rig_test(tmp_path_factory):
    """The rig sequence, its raw analysis and the machine log's path."""
    t = np.arange(8) * INTERVAL
    jaw = SPEED * np.maximum(t + DT - START, 0.0)
    seq = sp.rig_sequence(jaw / 7.0)  # rig_sequence's clamps are 7 mm apart
    mt = np.arange(0.0, 12.0, 0.02)
    cross = SPEED * np.maximum(mt - START, 0.0)
    rows = [f"{a:.2f},{STIFFNESS * c:.5f},{c:.6f}" for a, c in zip(mt, cross, strict=True)]
    log = tmp_path_factory.mktemp("machine") / "machine.csv"
    log.write_text("Time [s],Force [N],Crosshead [mm]\n" + "\n".join(rows) + "\n")
    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    return seq, params, analyze(seq.frames, seq.corners, params), log


def _rect(region) -> np.ndarray:
    r0, c0, r1, c1 = region
    return np.array([[r0, c0], [r0, c1], [r1, c1], [r1, c0]])


def _apply(viewer, qtbot, rig_test) -> PaperStrainWidget:
    """The analysis dock with the raw analysis as tracked, then plates and log applied."""
    seq, params, raw, log = rig_test
    layer = viewer.add_image(np.stack(seq.frames), name="rig", contrast_limits=[0, 1])
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    state, plates = widget.state, widget.plates
    state.set_image(layer)
    state.set_corners(seq.corners)
    state.set_params(params)
    state.begin_run()
    state.set_analysis(raw)  # as "Track" leaves it
    plates.add_regions()
    viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region)]
    viewer.layers[MOVING_LAYER].data = [_rect(seq.moving_region)]
    plates.rows.setValue(3)
    plates.cols.setValue(7)
    plates.log_path.setText(str(log))
    plates.interval.setValue(INTERVAL)
    plates.width_mm.setValue(WIDTH)
    plates.thickness_mm.setValue(THICKNESS)
    with qtbot.waitSignal(state.analysis_changed, timeout=60000):
        assert plates.apply() is not None
    qtbot.waitUntil(lambda: plates.worker is None, timeout=10000)
    return widget


def test_sync_and_force_plots_show_the_engines_data_and_follow_the_frame(
    make_napari_viewer, qtbot, rig_test, tmp_path
):
    seq, _, raw, log_path = rig_test
    viewer = make_napari_viewer()
    widget = _apply(viewer, qtbot, rig_test)
    plots, rig = widget.machine_plots, widget.plates.rig
    assert rig is not None and plots.rig is rig and rig.sync is not None
    assert viewer.window.dock_widgets["Machine plots"] is plots
    log = read_machine_log(log_path)
    dt, t = rig.sync.dt, rig.time_s
    assert abs(dt - DT) < 0.1 * INTERVAL
    np.testing.assert_array_equal(t, np.arange(8) * INTERVAL)

    # Sync: the jaw per frame at image time + dt, in crosshead units (fitted scale and
    # offset undone), over the log's crosshead against machine time.
    jaw = plots.curves["jaw"]
    np.testing.assert_allclose(jaw.get_xdata(), t + dt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        jaw.get_ydata(), (rig.jaw_mm - rig.sync.offset_mm) / rig.sync.scale, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(jaw.get_ydata(), seq.jaw_mm, atol=3e-4)  # the truth
    cross = plots.curves["crosshead"]
    x = np.asarray(cross.get_xdata())
    assert x.min() < t[0] + dt and x.max() > t[-1] + dt  # the frames' span, and a margin
    near = np.isin(log.time_s, x)
    np.testing.assert_array_equal(cross.get_ydata(), log.crosshead_mm[near])
    # The curve read at the frames' shifted times is the engine's crosshead per frame.
    shifted = np.interp(t + dt, x, cross.get_ydata())
    np.testing.assert_allclose(shifted, machine_at(t, dt, log.time_s, log.crosshead_mm))
    np.testing.assert_allclose(shifted, rig.crosshead_mm)
    np.testing.assert_allclose(plots.curves["residual"].get_ydata(), 1000 * rig.sync.residual_mm)
    title = plots.curves["jaw"].axes.get_title()
    assert f"dt = {dt:+.3f} s +- {rig.sync.dt_uncertainty:.3f} s" in title
    assert f"residual {rig.sync.residual_rms_mm * 1000:.3g} um" in title

    # Force at each frame's synchronised time against the optical mean strains.
    strain = rig.analysis.strain
    assert rig.analysis is widget.state.analysis  # the compensated analysis
    force = force_at(t, dt, log)
    for key, mean in (("sy", strain.mean_y), ("sx", strain.mean_x)):
        np.testing.assert_allclose(plots.curves[key].get_xdata(), 100 * mean)
        np.testing.assert_array_equal(plots.curves[key].get_ydata(), force)
    np.testing.assert_allclose(force, STIFFNESS * seq.jaw_mm, atol=1.2)  # dt's error
    # The break is the log's sample of maximum force, with the strain interpolated there.
    seen = (log.time_s >= t[0] + dt) & (log.time_s <= t[-1] + dt)  # the frames' span
    peak = log.force_n[seen].max()
    assert plots.curves["break"].get_ydata()[0] == rig.tensile.break_force_n == peak
    assert plots.curves["break"].get_xdata()[0] == rig.tensile.stretch_at_break_pct

    # Stepping frames moves both markers, blitted onto the saved background.
    qtbot.waitUntil(lambda: plots.blitter.background is not None, timeout=10000)
    background = plots.blitter.background
    for f in (2, 6, 7):
        viewer.dims.set_current_step(0, f)
        assert plots.shown_frame == f
        xs, ys = plots.sync_marker.get_data()
        np.testing.assert_allclose([xs[0], ys[0]], [t[f] + dt, jaw.get_ydata()[f]])
        xs, ys = plots.force_marker.get_data()
        np.testing.assert_allclose(xs, 100 * np.array([strain.mean_y[f], strain.mean_x[f]]))
        np.testing.assert_array_equal(ys, [force[f], force[f]])
        assert plots.frame_label.get_text() == f"frame {f}"
    assert plots.blitter.background is background  # no full redraw per frame

    # Tensile stress instead of force; the marker still on the current frame.
    plots.quantity.setCurrentText("Tensile stress (MPa)")
    np.testing.assert_allclose(plots.curves["sy"].get_ydata(), force / (WIDTH * THICKNESS))
    assert plots.force_marker.get_data()[1][0] == rig.stress_mpa[7]

    # Export, markers included; the markers stay animated for blitting afterwards.
    png, svg = plots.save(tmp_path / "machine.png"), plots.save(tmp_path / "machine.svg")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in svg.read_bytes()[:1000]
    assert plots.force_marker.get_animated() and plots.sync_marker.get_animated()
    with pytest.raises(ValueError, match=r"\.png, \.svg or \.pdf"):
        plots.save(tmp_path / "machine.txt")

    # A new tracking run has no plates applied: the curves go.
    widget.state.set_analysis(raw)
    assert plots.rig is None and plots.curves == {} and plots.force_marker is None


def test_without_a_found_shift_or_a_log_the_plots_say_what_is_missing(
    make_napari_viewer, qtbot, rig_test
):
    seq, _, raw, log_path = rig_test
    viewer = make_napari_viewer()
    layer = viewer.add_image(np.stack(seq.frames), name="rig", contrast_limits=[0, 1])
    state = AnalysisState(viewer)
    state.set_image(layer)
    plots = MachinePlotsWidget(viewer, state)
    qtbot.addWidget(plots)
    assert plots.curves == {} and not plots.quantity.isEnabled()
    # The shift given (as a project's --time-shift), no thickness: force, no sync, no stress.
    t = np.arange(8) * INTERVAL
    log = read_machine_log(log_path)
    common = dict(moving_region=seq.moving_region, pattern=(3, 7), times=t)
    given = run_rig(seq.frames, raw, log=log, time_shift_s=DT, width_mm=WIDTH, **common)
    plots.show_rig(given)
    drawn = {"sy", "sx", "break", "local0_eyy", "local0_exx"}  # the centre node's too
    assert set(plots.curves) == drawn and plots.sync_marker is None
    assert not plots.quantity.isEnabled()
    np.testing.assert_array_equal(plots.curves["sy"].get_ydata(), force_at(t, DT, log))
    viewer.dims.set_current_step(0, 4)
    assert plots.force_marker.get_data()[1][0] == given.force_n[4]
    texts = [x.get_text() for x in plots.figure.subfigs[0].axes[0].texts]
    assert texts == ["the time shift was given, not found from the moving plate"]
    # Plates without a log: nothing to plot, and the frame slider is a no-op.
    plots.show_rig(run_rig(seq.frames, raw, **common))
    assert plots.curves == {} and plots.force_marker is None
    viewer.dims.set_current_step(0, 5)
    assert plots.shown_frame is None


def _local_xy(plots, key: str) -> tuple[np.ndarray, np.ndarray]:
    line = plots.curves[key]
    return np.asarray(line.get_xdata()), np.asarray(line.get_ydata())


def _assert_node_drawn(plots, rig, node: tuple[int, int], y: np.ndarray) -> None:
    """The plotted local curves are the engine's eyy and exx of ``node``, against ``y``."""
    (want,) = local_curves(rig.analysis, [NodeChoice.node(*node)], rig.force_n)
    assert plots.local_curve.first == node
    assert (plots.local.row.value(), plots.local.col.value()) == node
    for key in ("eyy", "exx"):
        x, got_y = _local_xy(plots, f"local0_{key}")
        np.testing.assert_array_equal(x, 100 * want.strains[key])
        np.testing.assert_array_equal(got_y, y)
    legend = [t.get_text() for t in plots.curves["sy"].axes.get_legend().get_texts()]
    assert f"eyy node ({node[0]}, {node[1]})" in legend


def test_local_strain_of_a_chosen_node_against_force_follows_the_frame(
    make_napari_viewer, qtbot, rig_test
):
    seq = rig_test[0]
    viewer = make_napari_viewer()
    widget = _apply(viewer, qtbot, rig_test)
    plots, rig = widget.machine_plots, widget.plates.rig
    force, eyy = rig.force_n, rig.analysis.strain.tensor["eyy"]
    local = plots.local
    assert local.enabled.isChecked() and local.choice() == NodeChoice.node(3, 3)
    # 7 x 8 nodes, base 2 m = 4 pitches: rows 2..4 and columns 2..5 have a local strain.
    assert (local.row.minimum(), local.row.maximum()) == (2, 4)
    assert (local.col.minimum(), local.col.maximum()) == (2, 5)
    _assert_node_drawn(plots, rig, (3, 3), force)  # the centre by default, with the means
    assert {"sy", "sx", "break", "local0_eyy", "local0_exx"} <= set(plots.curves)
    # The generated strain is uniform: any node's eyy is the truth (25 microstrain, as
    # tests/cli/test_cli_machine.py), the force its frame's.
    np.testing.assert_allclose(plots.local_curve.strains["eyy"], seq.true_strain_y, atol=25e-6)

    # The spin boxes choose the node (one redraw per change).
    local.row.setValue(2)
    local.col.setValue(5)
    _assert_node_drawn(plots, rig, (2, 5), force)

    # Selecting a tracked marker selects its node: (4, 2), then an edge node (0, 7),
    # which has no local strain, gives the nearest node that has one, (2, 5).
    widget.track.add_layers(rig.analysis)  # the layer a tracking run leaves
    layer = viewer.layers[TRACKED_LAYER]
    features = layer.features

    def marker(row: int, col: int) -> int:
        at = (features["grid_row"] == row) & (features["grid_col"] == col)
        return int(np.flatnonzero(at & (features["frame"] == 0))[0])

    layer.selected_data = {marker(4, 2)}
    _assert_node_drawn(plots, rig, (4, 2), force)
    layer.selected_data = {marker(0, 7)}
    _assert_node_drawn(plots, rig, (2, 5), force)
    layer.selected_data = {marker(1, 1), marker(4, 4)}  # two markers (a box): kept
    _assert_node_drawn(plots, rig, (2, 5), force)
    local.max_button.click()
    _assert_node_drawn(plots, rig, max_strain_node({"eyy": eyy}), force)
    local.centre_button.click()
    _assert_node_drawn(plots, rig, (3, 3), force)

    # Stepping frames moves the node's (eyy, F) and (exx, F) points, blitted.
    qtbot.waitUntil(lambda: plots.blitter.background is not None, timeout=10000)
    background = plots.blitter.background
    curve = plots.local_curve.strains
    for f in (1, 5, 7):
        viewer.dims.set_current_step(0, f)
        xs, ys = plots.local_marker.get_data()
        np.testing.assert_array_equal(xs, 100 * np.array([curve["eyy"][f], curve["exx"][f]]))
        np.testing.assert_array_equal(ys, [force[f], force[f]])
    assert plots.blitter.background is background

    # Stress instead of force: the local curves too; unchecked, they go.
    plots.quantity.setCurrentText("Tensile stress (MPa)")
    _assert_node_drawn(plots, rig, (3, 3), rig.stress_mpa)
    assert plots.local_marker.get_data()[1][0] == rig.stress_mpa[7]
    local.enabled.setChecked(False)
    assert local.choice() is None and plots.local_marker is None
    assert not any(k.startswith("local") for k in plots.curves)
    assert not local.row.isEnabled()

    # A new tracking run, then plates applied again on the same grid: the node is kept.
    local.set_node(4, 2)
    assert local.enabled.isChecked()
    widget.state.set_analysis(rig_test[2])
    assert plots.rig is None and local.choice() is None and not local.enabled.isEnabled()
    plots.show_rig(rig)
    _assert_node_drawn(plots, rig, (4, 2), rig.stress_mpa)
    # The frame steps started previews of the frame shown: none may outlive the viewer.
    qtbot.waitUntil(lambda: not widget.tune.busy, timeout=20000)
