"""Step 2, the live preview, and step 3, corrections from edits of the frame-0 grid."""

from __future__ import annotations

import time

import numpy as np
import pytest

from napari_paperstrain._widgets._state import GRID_LAYER, MAXIMA_LAYER
from napari_paperstrain._widgets.correct import edits_to_corrections
from napari_paperstrain.engine.grid import Corrections, GridAssignment
from napari_paperstrain.engine.pipeline import setup_first_frame

pytestmark = pytest.mark.gui


def _estimated(widget, qtbot):
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=10000)
    return widget.state.first


def test_defaults_come_from_the_engine_estimates(analysis_widget, demo, qtbot):
    first = _estimated(analysis_widget, qtbot)
    tune = analysis_widget.tune
    auto = setup_first_frame(demo.frames[0], demo.corners)
    assert tune.res.value() == pytest.approx(auto.res_px_per_mm, abs=1e-3)
    assert tune.dot.value() == pytest.approx(auto.dot_mm, abs=1e-3)
    assert tune.threshold.value() == pytest.approx(auto.threshold, rel=1e-4)
    assert tune.res.value() == pytest.approx(demo.res_px_per_mm, rel=0.01)
    assert first.assignment.valid.shape == (15, 12)
    grid = analysis_widget.viewer.layers[GRID_LAYER]
    assert len(grid.data) == first.assignment.valid.sum()
    assert set(grid.features.columns) >= {"grid_row", "grid_col"}


def test_threshold_slider_updates_the_maxima_preview(analysis_widget, qtbot):
    _estimated(analysis_widget, qtbot)
    tune, viewer = analysis_widget.tune, analysis_widget.viewer
    maxima = viewer.layers[MAXIMA_LAYER]
    n_auto = len(maxima.data)
    assert n_auto == tune.n_maxima >= 15 * 12
    assert np.all(maxima.data[:, 0] == viewer.dims.current_step[0])  # on the frame shown
    tune.slider.setValue(tune.slider.minimum())  # every ripple of the paper is a maximum
    qtbot.waitUntil(lambda: len(maxima.data) > n_auto, timeout=5000)
    n_low = len(maxima.data)
    tune.slider.setValue(tune.slider.maximum())  # three times the automatic threshold
    qtbot.waitUntil(lambda: len(maxima.data) < n_auto, timeout=5000)
    assert len(maxima.data) < n_auto < n_low
    # The preview follows the frame shown.
    viewer.dims.set_current_step(0, 3)
    qtbot.waitUntil(lambda: len(maxima.data) and np.all(maxima.data[:, 0] == 3), timeout=5000)
    t0 = time.perf_counter()
    tune.update_preview()
    print(
        f"preview update {1e3 * (time.perf_counter() - t0):.1f} ms "
        f"(reported {1e3 * tune.last_preview_seconds:.1f} ms)"
    )


def _toy_assignment():
    nodes = np.stack(np.meshgrid(np.arange(4.0), np.arange(5.0), indexing="ij"), -1) * 20.0
    positions = nodes + 0.3
    valid = np.ones((4, 5), bool)
    positions[1, 2] = np.nan
    valid[1, 2] = False
    return GridAssignment(positions, valid, nodes)


def test_edits_translate_into_corrections():
    a = _toy_assignment()
    rc = np.argwhere(a.valid)
    pts = a.positions[a.valid].copy()
    rows, cols = rc[:, 0], rc[:, 1]
    keep = ~((rows == 3) & (cols == 4))  # delete node (3, 4)
    pts[(rows == 0) & (cols == 0)] += (2.0, 1.0)  # drag node (0, 0)
    pts = np.vstack([pts[keep], [[21.0, 39.0], [500.0, 500.0]]])  # add at (1, 2) and far off
    rows = np.append(rows[keep], [-1, -1])
    cols = np.append(cols[keep], [-1, -1])
    corr, problems = edits_to_corrections(a, pts, rows, cols, Corrections(), 20.0)
    assert corr.deleted == ((3, 4),)
    assert corr.forced == ((0, 0, 2.3, 1.3), (1, 2, 21.0, 39.0))
    assert len(problems) == 1 and "not within half a pitch" in problems[0]
    # Points left as drawn keep the earlier corrections.
    again, _ = edits_to_corrections(
        a, a.positions[a.valid], *np.argwhere(a.valid).T, Corrections(deleted=((1, 2),)), 20.0
    )
    assert again == Corrections(deleted=((1, 2),))


def test_deleting_a_grid_point_becomes_a_kept_correction(analysis_widget, qtbot):
    first = _estimated(analysis_widget, qtbot)
    grid = analysis_widget.viewer.layers[GRID_LAYER]
    analysis_widget.correct.start_editing()
    assert analysis_widget.viewer.layers.selection.active is grid
    feats = grid.features
    k = int(np.flatnonzero((feats["grid_row"] == 5) & (feats["grid_col"] == 6))[0])
    grid.selected_data = {k}
    grid.remove_selected()
    assert analysis_widget.state.corrections.deleted == ((5, 6),)
    qtbot.waitUntil(lambda: not analysis_widget.state.first.assignment.valid[5, 6], timeout=5000)
    assert len(grid.data) == first.assignment.valid.sum() - 1
    assert "1 node(s) deleted" in analysis_widget.correct.status.text()
    # Add it back by clicking near the empty node: it becomes a forced node.
    y, x = first.assignment.positions[5, 6]
    grid.add([0.0, y + 1.0, x - 1.0])
    assert analysis_widget.state.corrections.deleted == ()
    assert [f[:2] for f in analysis_widget.state.corrections.forced] == [(5, 6)]
    qtbot.waitUntil(lambda: analysis_widget.state.first.assignment.valid[5, 6], timeout=5000)
    # The engine refined the hand-placed point back onto the dot.
    np.testing.assert_allclose(
        analysis_widget.state.first.assignment.positions[5, 6],
        first.assignment.positions[5, 6],
        atol=0.05,
    )
