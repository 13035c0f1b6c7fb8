"""The plates widget: a rectangle per plate, corners on screen, compensation applied."""

from __future__ import annotations

import numpy as np
import pytest

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.gui import AnalysisState
from napari_paperstrain.gui._qt.plates import (
    CORNERS_LAYER,
    FIXED_LAYER,
    MOVING_LAYER,
    PlatesWidget,
)

pytestmark = pytest.mark.gui


def _rect(region) -> np.ndarray:
    r0, c0, r1, c1 = region
    return np.array([[r0, c0], [r0, c1], [r1, c1], [r1, c0]])


def test_plate_rectangles_corners_and_compensation(make_napari_viewer, qtbot):
    seq = sp.rig_sequence(np.linspace(0.0, 0.01, 4))
    viewer = make_napari_viewer()
    layer = viewer.add_image(np.stack(seq.frames), name="rig", contrast_limits=[0, 1])
    state = AnalysisState(viewer)
    widget = PlatesWidget(viewer, state)
    qtbot.addWidget(widget)
    state.set_image(layer)
    widget.add_regions()
    assert viewer.layers[FIXED_LAYER].shape_type == ["rectangle"]
    # The user moves the default rectangles over the plates.
    viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region)]
    viewer.layers[MOVING_LAYER].data = [_rect(seq.moving_region)]
    widget.rows.setValue(3)
    widget.cols.setValue(7)
    viewer.dims.set_current_step(0, 2)
    found = widget.find_corners()
    assert np.abs(found[FIXED_LAYER] - seq.fixed_corners[2]).max() < 0.003
    assert np.abs(found[MOVING_LAYER] - seq.moving_corners[2]).max() < 0.003
    corners = viewer.layers[CORNERS_LAYER].data
    assert corners.shape == (42, 3) and (corners[:, 0] == 2).all()

    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    state.set_corners(seq.corners)
    state.set_params(params)
    raw = analyze(seq.frames, seq.corners, params)
    state.begin_run()
    state.set_analysis(raw)
    with qtbot.waitSignal(state.analysis_changed, timeout=60000) as blocker:
        assert widget.apply() is not None
    qtbot.waitUntil(lambda: widget.worker is None, timeout=10000)
    compensated = blocker.args[0]
    assert compensated is widget.rig.analysis and state.analysis_is_current()
    # The strains (the bases' lengths) do not see the camera's drift and 0.8 degree turn;
    # the displacements do: the bottom row's slip is off by the drift unless compensated
    # (that row sits half a pitch above the fixed clamp, so it rises by strain x 0.5 mm).
    true_slip = -seq.true_strain_y * 0.5 * seq.spec.pitch_mm
    assert np.abs(raw.slip_mm - true_slip).max() > 0.05
    assert np.abs(compensated.slip_mm - true_slip).max() < 1e-4
    assert np.abs(compensated.strain.mean_y - seq.true_strain_y).max() < 20e-6
    np.testing.assert_allclose(widget.rig.jaw_mm, seq.jaw_mm, atol=2e-4)
    assert "camera motion removed" in widget.status.text()

    # A fixed region moved onto the dot grid, where no board is: Apply fails in one line
    # naming the plate, and the results on screen stay.
    (r0, c0), (r1, c1) = seq.corners.min(axis=0), seq.corners.max(axis=0)
    viewer.layers[FIXED_LAYER].data = [_rect((r0, c0, 0.5 * (r0 + r1), 0.5 * (c0 + c1)))]
    assert widget.apply() is not None
    qtbot.waitUntil(lambda: widget.worker is None, timeout=60000)
    status = widget.status.text()
    assert status.startswith("Plates failed: ") and len(status.splitlines()) == 1
    assert "fixed" in status.lower(), status
    assert state.analysis is compensated


def test_apply_before_tracking_is_refused(make_napari_viewer, qtbot):
    viewer = make_napari_viewer()
    state = AnalysisState(viewer)
    widget = PlatesWidget(viewer, state)
    qtbot.addWidget(widget)
    assert widget.apply() is None
    assert widget.find_corners() == {}


def test_plates_drawn_before_tracking_are_followed_in_the_same_pass(
    make_napari_viewer, qtbot, monkeypatch
):
    """Regions drawn before "Track all frames": Apply to results reads no frame again."""
    import napari_paperstrain.engine.rig._apply as rig_module
    from napari_paperstrain.gui import ROI_LAYER, roi_layer_kwargs
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget
    from napari_paperstrain.workflow import apply_rig

    seq = sp.rig_sequence(np.linspace(0.0, 0.01, 4))
    viewer = make_napari_viewer()
    viewer.add_image(np.stack(seq.frames), name="rig", contrast_limits=[0, 1])
    viewer.add_points(seq.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    widget.tune.res.setValue(seq.spec.res_px_per_mm)
    widget.tune.dot.setValue(seq.spec.dot_mm)
    plates, state = widget.plates, widget.state
    plates.add_regions()
    viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region)]
    viewer.layers[MOVING_LAYER].data = [_rect(seq.moving_region)]
    plates.rows.setValue(3)
    plates.cols.setValue(7)
    qtbot.waitUntil(lambda: state.first is not None and not widget.tune.busy, timeout=20000)
    with qtbot.waitSignal(state.analysis_changed, timeout=60000):
        assert widget.track.start() is not None
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)
    assert state.plate_pass.for_run(plates.options(), state.tracked) is not None
    two_pass = apply_rig(seq.frames, state.tracked.tracks, plates.options())[1]

    def read_again(*args, **kwargs):
        raise AssertionError("the frames were read again for the plates")

    monkeypatch.setattr(rig_module, "track_plates", read_again)
    with qtbot.waitSignal(state.analysis_changed, timeout=60000):
        assert plates.apply() is not None
    qtbot.waitUntil(lambda: plates.worker is None, timeout=10000)
    assert "camera motion removed" in plates.status.text()
    np.testing.assert_array_equal(plates.rig.fixed.corners, two_pass.fixed.corners)
    np.testing.assert_array_equal(plates.rig.jaw_mm, two_pass.jaw_mm)
    np.testing.assert_array_equal(
        plates.rig.analysis.strain.mean_y, two_pass.analysis.strain.mean_y
    )
    # A region moved after the tracking: the plates followed then no longer apply.
    viewer.layers[FIXED_LAYER].data = [_rect(seq.fixed_region) + 1.0]
    assert state.plate_pass.for_run(plates.options(), state.tracked) is None
