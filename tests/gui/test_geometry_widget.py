"""The camera-geometry panel: choice into the shared Parameters, report of the frame-0 grid."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from napari_paperstrain.engine.synth import Camera, Motion, PaperSpec, make_camera_sequence
from napari_paperstrain.gui import ROI_LAYER, roi_layer_kwargs
from napari_paperstrain.gui._qt.geometry import NO_GRID_TEXT

pytestmark = pytest.mark.gui
TIMEOUT_MS = 60000


def _choose(widget, geometry: str) -> None:
    combo = widget.camera_geometry.geometry_combo
    combo.setCurrentIndex(combo.findData(geometry))


def _report_settled(widget, qtbot, needle: str) -> str:
    qtbot.waitUntil(
        lambda: (
            not widget.tune.busy and not widget.camera_geometry.busy and needle in _text(widget)
        ),
        timeout=TIMEOUT_MS,
    )
    return _text(widget)


def _text(widget) -> str:
    return widget.camera_geometry.report.text()


def test_choice_goes_into_the_parameters_and_survives_the_parameters_step(tracking_widget, qtbot):
    widget, state = tracking_widget, tracking_widget.state
    panel = widget.camera_geometry
    text = _report_settled(widget, qtbot, "Grid fit residual (homography)")
    assert state.params.geometry == "scale" and not panel.lens_check.isEnabled()
    # The demo looks along the sample normal: no tilt to speak of, nothing missing.
    assert "missing dots: 0" in text and "optical axis" not in text
    _choose(widget, "projective")
    assert state.params.geometry == "projective" and panel.lens_check.isEnabled()
    panel.lens_check.setChecked(True)
    assert state.params.lens_distortion
    text = _report_settled(widget, qtbot, "Grid fit residual (homography and lens)")
    assert "(corrected)" in text
    # The parameters step publishes Parameters of its own controls: the choice stays.
    widget.tune.base_m.setValue(1)
    widget.tune.flush()
    qtbot.waitUntil(lambda: not widget.tune.busy, timeout=TIMEOUT_MS)
    assert state.params.base_m == 1
    assert state.params.geometry == "projective" and state.params.lens_distortion
    # Tracking (which flushes the parameters step first) maps with the homography and lens.
    with qtbot.waitSignal(state.analysis_changed, timeout=TIMEOUT_MS):
        assert widget.track.start() is not None
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=TIMEOUT_MS)
    assert (
        state.analysis.params.geometry == "projective" and state.analysis.mapping.lens is not None
    )
    assert state.analysis_is_current()
    _choose(widget, "scale")
    assert state.params.geometry == "scale" and not state.params.lens_distortion
    assert not panel.lens_check.isEnabled()
    state.set_first(None)
    assert _text(widget) == NO_GRID_TEXT


def test_geometry_set_elsewhere_is_shown_and_kept(tracking_widget, qtbot):
    widget, state = tracking_widget, tracking_widget.state
    _report_settled(widget, qtbot, "Grid fit residual")
    lens = (-0.01, 0.0, 0.0, 0.0)  # a calibrated lens, as a project may hold
    state.set_params(replace(state.params, geometry="projective", lens_coefficients=lens))
    panel = widget.camera_geometry
    assert panel.geometry_combo.currentData() == "projective" and not panel.lens_check.isChecked()
    widget.tune.base_m.setValue(1)
    widget.tune.flush()
    qtbot.waitUntil(lambda: not widget.tune.busy, timeout=TIMEOUT_MS)
    assert state.params.geometry == "projective" and state.params.lens_coefficients == lens
    _report_settled(widget, qtbot, "Grid fit residual (homography and lens)")


def test_tilted_view_warns_with_one_scale_and_not_with_the_homography(make_napari_viewer, qtbot):
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    spec = PaperSpec(texture=0.0, noise_sigma=0.002, seed=3)  # 12 x 16 dots, 24 px/mm
    seq = make_camera_sequence(spec, Camera(tilt_x_deg=15.0), [Motion()])
    viewer = make_napari_viewer()
    viewer.add_image(seq.frames[0], name="tilted", contrast_limits=[0, 1])
    viewer.add_points(seq.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    text = _report_settled(widget, qtbot, "optical axis")
    tilt = float(text.split("Tilt: ")[1].split(" deg")[0])
    assert tilt == pytest.approx(15.0, abs=0.5)
    assert "Grid fit residual (homography)" in text
    residual = float(text.split("): ")[1].split(" px")[0])
    assert residual < 0.05  # a flat grid through a pinhole: a homography holds exactly
    _choose(widget, "projective")
    text = _report_settled(widget, qtbot, "No warnings.")
    assert "optical axis" not in text
    assert np.isfinite(widget.state.first.assignment.positions).all()
