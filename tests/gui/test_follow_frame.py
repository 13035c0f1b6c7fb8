"""Scrolling the frames of a tracked stack: the plots and strain maps follow each step."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from napari_paperstrain.gui._qt.results import STRAIN_LAYERS, grid_affine

pytestmark = pytest.mark.gui


def test_stepping_the_frame_slider_moves_the_plot_marker(tracking_widget, qtbot):
    widget = tracking_widget
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=10000)
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=60000):
        widget.track.start()
    a = widget.state.analysis
    viewer, plots = widget.viewer, widget.plots
    eps_y = viewer.layers["eps_y"]
    # Forwards one step at a time, as the slider's arrow keys do, then back to frame 0.
    steps = [*range(1, a.n_frames), *range(a.n_frames - 2, -1, -1)]
    for f in steps:
        viewer.dims.set_current_step(0, f)
        assert plots.shown_frame == f
        x, y = plots.frame_marker.get_data()
        np.testing.assert_allclose([x[0], y[0]], [a.strain.mean_y[f], a.poisson[f]])
        _, profile = plots._prof_y.get_data()
        np.testing.assert_allclose(profile, a.profile_y[f], equal_nan=True)
        assert plots.frame_label.get_text() == f"frame {f}"
        # The strain maps shown sit on the dots of the frame shown (a hidden one joins
        # it when shown: test_a_frame_step_after_tracking_moves_only_what_is_shown).
        want = grid_affine(a.positions[f], a.valid[f])
        for name in STRAIN_LAYERS:
            if viewer.layers[name].visible:
                np.testing.assert_allclose(viewer.layers[name].affine.affine_matrix, want)
        # The affine is a least-squares fit: each node within a small part of its dot.
        node = a.positions[f, 3, 4]
        np.testing.assert_allclose(eps_y.data_to_world([f, 3, 4])[1:], node, atol=0.25)
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=10000)


def test_blitted_frame_equals_a_full_redraw(tracking_widget, qtbot, tmp_path):
    """Following the frame blits its artists; the pixels are those of a full draw."""
    widget = tracking_widget
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=10000)
    with qtbot.waitSignal(widget.state.analysis_changed, timeout=60000):
        widget.track.start()
    canvas = widget.plots.canvas
    canvas.draw()  # the background the steps are blitted onto
    for f in (3, 6, 1):
        widget.viewer.dims.set_current_step(0, f)
        blitted = np.array(canvas.buffer_rgba())
        canvas.draw()
        np.testing.assert_array_equal(blitted, np.asarray(canvas.buffer_rgba()))
        assert widget.plots.frame_label.get_text() == f"frame {f}"
    # A saved figure holds the frame's artists too: it differs from frame to frame.
    saved = []
    for f in (1, 6):
        widget.viewer.dims.set_current_step(0, f)
        path = widget.plots.save(tmp_path / f"frame_{f}.png")
        saved.append(np.asarray(Image.open(path)))
    assert saved[0].shape == saved[1].shape and (saved[0] != saved[1]).any()
    canvas.draw()
    widget.viewer.dims.set_current_step(0, 2)  # blitting goes on after a save
    blitted = np.array(canvas.buffer_rgba())
    canvas.draw()
    np.testing.assert_array_equal(blitted, np.asarray(canvas.buffer_rgba()))
