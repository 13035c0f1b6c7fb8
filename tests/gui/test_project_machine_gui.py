"""Projects with plates in napari: save the plates and log, rerun headless, open again.

A generated rig test (two plates, a drifting and turning camera, 1 % strain) written as
16-bit TIFFs beside a plain-CSV machine log, opened with the plugin's reader; every step
goes through the real widgets and layers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _project_widget import open_widget, save

from _rig_lab import DT
from napari_paperstrain.cli import main
from napari_paperstrain.engine import Parameters
from napari_paperstrain.gui import ROI_LAYER
from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget
from napari_paperstrain.gui._qt.plates import FIXED_LAYER, MOVING_LAYER
from napari_paperstrain.project import (
    load_project,
    new_project,
    results_current,
    results_dir,
    rig_options,
    rig_record,
    save_project,
)
from napari_paperstrain.workflow import RigOptions

pytestmark = pytest.mark.gui

MACHINE = ("plates.npz", "sync.json", "tensile.json", "sync.png", "force_strain.png",
           "local_strain_force.csv")  # fmt: skip


def _rect(region) -> np.ndarray:
    r0, c0, r1, c1 = region
    return np.array([[r0, c0], [r0, c1], [r1, c1], [r1, c0]])


def _track_with_plates(gui: PaperStrainWidget, seq, lab: Path, qtbot) -> None:
    """ROI, parameters and tracking; then the plates and the log, applied."""
    state = gui.state
    params = Parameters(res_px_per_mm=18.0, dot_mm=seq.spec.dot_mm)
    gui.tune.set_parameters(params)
    gui.roi.start_picking()
    for k in (1, 3, 0, 2):  # in no particular order, as a user might
        gui.viewer.layers[ROI_LAYER].add(seq.corners[k])
    qtbot.waitUntil(lambda: state.first is not None and state.corners is not None, timeout=30000)
    gui.tune.flush()
    assert state.params == gui.tune.parameters()  # the threshold as the preview found it
    assert (state.params.res_px_per_mm, state.params.dot_mm) == (18.0, params.dot_mm)
    with qtbot.waitSignal(state.analysis_changed, timeout=120000):
        assert gui.track.start() is not None
    qtbot.waitUntil(lambda: gui.track.worker is None, timeout=10000)
    tracked = state.analysis

    plates = gui.plates
    plates.add_regions()
    gui.viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region)]  # moved by the user
    gui.viewer.layers[MOVING_LAYER].data = [_rect(seq.moving_region)]
    plates.rows.setValue(3)
    plates.cols.setValue(7)
    plates.log_path.setText(str(lab / "machine.csv"))
    plates.interval.setValue(1.0)
    plates.width_mm.setValue(15.0)
    plates.thickness_mm.setValue(0.1)
    with qtbot.waitSignal(state.analysis_changed, timeout=120000):
        assert plates.apply() is not None
    qtbot.waitUntil(lambda: plates.worker is None, timeout=10000)
    assert state.rig is plates.rig and state.analysis is plates.rig.analysis
    assert state.tracked is tracked and state.analysis_is_current()
    assert abs(state.rig.dt_s - DT) < 0.1  # a tenth of the frame interval
    # The camera's drift is removed from the displacements (the bottom row's slip; the
    # strains, the bases' lengths, never saw it): within 20 microstrain and 0.1 um.
    true_slip = -seq.true_strain_y * 0.5 * seq.spec.pitch_mm
    assert np.abs(tracked.slip_mm - true_slip).max() > 0.05
    assert np.abs(state.analysis.slip_mm - true_slip).max() < 1e-4
    assert np.abs(state.analysis.strain.mean_y - seq.true_strain_y).max() < 20e-6
    # Applying again compensates the tracked markers, not the compensated ones.
    first = state.analysis
    with qtbot.waitSignal(state.analysis_changed, timeout=120000):
        plates.apply()
    qtbot.waitUntil(lambda: plates.worker is None, timeout=10000)
    assert state.analysis is not first and state.tracked is tracked
    np.testing.assert_array_equal(state.analysis.positions, first.positions)


def _assert_same_results(a: Path, b: Path) -> None:
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
    for name in ("markers.csv", "strain.csv", "sync.png", "force_strain.png",
                 "local_strain_force.csv"):  # fmt: skip
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for name in ("summary.json", "sync.json", "tensile.json"):
        assert json.loads((a / name).read_text()) == json.loads((b / name).read_text()), name
    for name in ("fields.npz", "plates.npz"):
        with np.load(a / name) as fa, np.load(b / name) as fb:
            assert set(fa.files) == set(fb.files), name
            for key in fa.files:
                np.testing.assert_array_equal(fa[key], fb[key], err_msg=f"{name} {key}")


def test_plates_are_saved_rerun_headless_and_restored(
    make_napari_viewer, rig_lab, qtbot, tmp_path
):
    seq, lab = rig_lab
    gui = open_widget(make_napari_viewer, lab / "frames")
    _track_with_plates(gui, seq, lab, qtbot)
    gui.machine_plots.local.set_node(99, 99)  # clamped: the last node with a local strain
    followed = gui.machine_plots.local.choice()
    assert followed is not None and followed.first != gui.machine_plots.local._nodes["centre"]
    path = lab / "test.json"
    save(gui, path, qtbot)
    assert "results in test.results" in gui.project.status.text()
    assert tuple(json.loads(path.read_text())["view"]["local_node"]) == followed.first
    rig = json.loads(path.read_text())["rig"]
    assert rig["machine_log"]["path"] == "machine.csv" and rig["plate_pattern"] == [3, 7]
    np.testing.assert_allclose(rig["fixed_plate"], _rect(seq.fixed_region), atol=1e-4)
    assert (rig["frame_interval_s"], rig["width_mm"], rig["thickness_mm"]) == (1.0, 15.0, 0.1)
    assert results_current(path)
    assert {p.name for p in results_dir(path).iterdir()} >= set(MACHINE)

    # paperstrain run on the saved file: the very files the GUI wrote.
    assert main(["run", str(path), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    (tmp_path / "cli" / "done.json").unlink()
    gui_done = json.loads((results_dir(path) / "done.json").read_text())
    assert set(gui_done["files"]) >= set(MACHINE)
    copy = tmp_path / "gui"
    copy.mkdir()
    for f in results_dir(path).iterdir():
        if f.name != "done.json":
            (copy / f.name).write_bytes(f.read_bytes())
    _assert_same_results(copy, tmp_path / "cli")

    # Opened in a new viewer: the plate rectangles, the log and the settings come back.
    again = open_widget(make_napari_viewer)
    with qtbot.waitSignal(again.project.opened, timeout=60000):
        assert again.project.open_from(path) is not None
    qtbot.waitUntil(lambda: again.project.worker is None, timeout=10000)
    qtbot.waitUntil(lambda: again.state.first is not None, timeout=30000)
    for name in (FIXED_LAYER, MOVING_LAYER):
        np.testing.assert_array_equal(again.viewer.layers[name].data[0],
                                      gui.viewer.layers[name].data[0])  # fmt: skip
        assert again.viewer.layers[name].shape_type == ["rectangle"]
    p1, p2 = gui.plates, again.plates
    assert p2.log_path.text() == str(lab / "machine.csv") and p2.pattern() == (3, 7)
    assert (p2.interval.value(), p2.width_mm.value(), p2.thickness_mm.value()) == (1.0, 15.0, 0.1)
    assert p2.options() == p1.options() == again.state.rig_options
    state = again.state
    assert state.analysis_is_current() and state.rig is None and state.tracked is None
    np.testing.assert_array_equal(state.analysis.positions, gui.state.analysis.positions)
    np.testing.assert_array_equal(state.analysis.strain.eps_y, gui.state.analysis.strain.eps_y)
    assert p2.apply() is None  # no tracked markers to apply the plates to: track first

    # The machine plots show the opened results' sync and forces without "Apply to
    # results": the log synced again to the saved image times and jaw travel gives the
    # very curves the applying viewer drew.
    shown, plots, before = state.shown_rig, again.machine_plots, gui.machine_plots
    assert plots.local.choice() == followed  # the node the saving viewer followed
    assert shown is state.restored_rig is plots.rig and shown.sync is not None
    assert again.viewer.window.dock_widgets["Machine plots"] is plots
    assert shown.sync.dt == gui.state.rig.sync.dt and shown.time_source == "interval"
    np.testing.assert_array_equal(shown.force_n, gui.state.rig.force_n)
    assert shown.tensile == gui.state.rig.tensile
    assert set(plots.curves) == set(before.curves)
    for key, line in before.curves.items():
        for get in ("get_xdata", "get_ydata"):
            want, got = getattr(line, get)(), getattr(plots.curves[key], get)()
            np.testing.assert_array_equal(got, want, err_msg=f"{key} {get}")
    assert plots.quantity.isEnabled()  # width and thickness: stress too
    again.viewer.dims.set_current_step(0, 6)
    assert plots.shown_frame == 6
    assert plots.force_marker.get_data()[1][0] == gui.state.rig.force_n[6]
    qtbot.waitUntil(lambda: not again.tune.busy, timeout=20000)  # the step's preview

    # Saved again where it was opened: its results still hold and are kept.
    stamp, saved_rig = (results_dir(path) / "done.json").stat().st_mtime_ns, load_project(path).rig
    save(again, path, qtbot)
    assert "results in test.results" in again.project.status.text()
    assert (results_dir(path) / "done.json").stat().st_mtime_ns == stamp
    assert results_current(path) and load_project(path).rig == saved_rig
    # Elsewhere, the results are not written (their plate files are not in memory).
    save(again, lab / "other.json", qtbot)
    assert "the plates were opened, not applied here" in again.project.status.text()
    assert not results_dir(lab / "other.json").exists()
    # A plate moved after applying: the project is saved, not the results.
    gui.viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region) + 1.0]
    save(gui, lab / "moved.json", qtbot)
    assert "plate settings are not those applied" in gui.project.status.text()
    assert not results_dir(lab / "moved.json").exists()


def test_settings_the_controls_do_not_show_are_kept(make_napari_viewer, rig_lab, qtbot):
    # A project written headless, with a box region and settings step 6 has no control
    # for (plate square, log columns, time shift, clamp length): opened and saved again
    # from napari, its rig section is unchanged.
    seq, lab = rig_lab
    options = RigOptions(
        fixed_region=tuple(seq.fixed_region),
        moving_region=tuple(map(tuple, _rect(seq.moving_region))),
        pattern=(3, 7),
        motion="similarity",
        square_mm=0.67,
        log_path=lab / "machine.csv",
        log_columns={"time": "Time", "force": 1, "crosshead": "Crosshead"},
        time_shift_s=1.37,
        clamp_length_mm=7.0,
    )
    params = Parameters(res_px_per_mm=18.0, dot_mm=seq.spec.dot_mm)
    project = new_project(lab / "frames", seq.corners, params, None, lab / "headless.json",
                          rig=rig_record(options, lab))  # fmt: skip
    path = save_project(project).path
    gui = open_widget(make_napari_viewer)
    with qtbot.waitSignal(gui.project.opened, timeout=60000):
        assert gui.project.open_from(path) is not None
    qtbot.waitUntil(lambda: gui.project.worker is None, timeout=10000)
    assert gui.plates.options() == options == rig_options(load_project(path))
    assert gui.plates.motion.currentText() == "similarity" and gui.plates.interval.value() == 0
    save(gui, lab / "again.json", qtbot)
    assert load_project(lab / "again.json").rig == load_project(path).rig
    # A plate moved by the user is saved as the vertices on screen; the rest is kept.
    gui.viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region) + 2.0]
    save(gui, lab / "moved.json", qtbot)
    moved = load_project(lab / "moved.json").rig
    np.testing.assert_allclose(moved.fixed_plate, _rect(seq.fixed_region) + 2.0, atol=1e-4)
    assert moved.model_copy(update={"fixed_plate": None}) == load_project(path).rig.model_copy(
        update={"fixed_plate": None}
    )
