"""Step 2, the live preview, and step 3, corrections from edits of the frame-0 grid."""

from __future__ import annotations

import numpy as np
import pytest
from napari.layers.base import ActionType

from napari_paperstrain.engine import setup_first_frame
from napari_paperstrain.engine.detect import detect_dots
from napari_paperstrain.engine.grid import Corrections, GridAssignment
from napari_paperstrain.engine.track import suspect_dots
from napari_paperstrain.gui import GRID_LAYER, MAXIMA_LAYER, ROI_LAYER
from napari_paperstrain.gui._qt.correct import SUSPECT_LAYER, edits_to_corrections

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
    qtbot.waitUntil(lambda: not tune.busy, timeout=5000)
    print(f"preview computed in {1e3 * tune.last_preview_seconds:.1f} ms (worker)")


def test_quick_slider_moves_end_on_the_last_value(analysis_widget, demo, qtbot):
    """Requests made while a preview runs replace each other; only the last is shown."""
    _estimated(analysis_widget, qtbot)
    tune, viewer, state = analysis_widget.tune, analysis_widget.viewer, analysis_widget.state
    qtbot.waitUntil(lambda: not tune.busy, timeout=10000)
    viewer.dims.set_current_step(0, 2)
    qtbot.waitUntil(lambda: not tune.busy, timeout=10000)
    maxima = viewer.layers[MAXIMA_LAYER]
    shown = []
    done = (ActionType.CHANGED, ActionType.ADDED, ActionType.REMOVED)
    maxima.events.data.connect(lambda e: e.action in done and shown.append(len(maxima.data)))
    auto = tune.slider.value()
    positions = [auto // 4, 2 * auto, auto // 2, 3 * auto, auto + 20]
    for position in positions:
        tune.slider.setValue(position)
        # No debounce: every move becomes a request while the first one is computing.
        tune.update_preview()
        assert tune.busy
    qtbot.waitUntil(lambda: not tune.busy, timeout=20000)
    assert len(shown) == 1  # the first result was stale, the middle requests never ran

    p = state.params
    assert tune.slider.value() == positions[-1]
    assert p.threshold == tune.threshold.value()
    pitch_px = p.res_px_per_mm * p.pitch_mm
    lo, hi = state.corners.min(axis=0) - pitch_px, state.corners.max(axis=0) + pitch_px
    want = detect_dots(
        demo.frames[2], p.res_px_per_mm, p.dot_mm, pitch_mm=p.pitch_mm, threshold=p.threshold,
        bbox=(*lo, *hi),
    )  # fmt: skip
    np.testing.assert_array_equal(maxima.data[:, 0], 2)
    np.testing.assert_allclose(maxima.data[:, 1:], want.maxima)
    assert tune.n_maxima == len(want.maxima)
    grid = setup_first_frame(demo.frames[0], state.corners, p, state.corrections).assignment
    np.testing.assert_array_equal(state.first.assignment.valid, grid.valid)
    np.testing.assert_allclose(state.first.assignment.positions, grid.positions, equal_nan=True)
    assert len(viewer.layers[GRID_LAYER].data) == grid.valid.sum()
    assert state.first.threshold == p.threshold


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
    rows0, cols0 = rows.copy(), cols.copy()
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
    # A point dragged onto its neighbour's dot: refused, the point stays a plain node.
    onto = a.positions[a.valid].copy()
    i, j = (np.flatnonzero((rows0 == 2) & (cols0 == c)) for c in (2, 3))
    onto[i] = onto[j] + 0.5
    corr, problems = edits_to_corrections(a, onto, rows0, cols0, Corrections(), 20.0)
    assert corr == Corrections()
    assert problems == [
        "grid point (2, 2) was dropped on the dot of grid point (2, 3); drag it onto its "
        "own dot, or delete it"
    ]
    # A point dragged 0.6 pitch from its node, onto no dot: refused, as it would track none.
    away = a.positions[a.valid].copy()
    away[np.flatnonzero((rows0 == 3) & (cols0 == 0))] += (0.0, 12.0)
    corr, problems = edits_to_corrections(a, away, rows0, cols0, Corrections(), 20.0)
    assert corr == Corrections()
    assert problems == [
        "grid point (3, 0) was dropped 12.3 px from its node, more than half a pitch "
        "(10.0 px); drag it onto its own dot, or delete it"
    ]
    # A point added near the empty node (1, 2) but on the dot node (1, 3) already has
    # (the grid is distorted there: that dot lies 7 px from node (1, 2)).
    positions = a.positions.copy()
    positions[1, 3] = (20.0, 47.0)
    bent = GridAssignment(positions, a.valid, a.nodes)
    added = np.vstack([positions[a.valid], [[20.0, 47.5]]])
    rows1, cols1 = np.append(rows0, -1), np.append(cols0, -1)
    corr, problems = edits_to_corrections(bent, added, rows1, cols1, Corrections(), 20.0)
    assert corr == Corrections()
    assert problems == [
        "the added point at (row 20.0, col 47.5) is on the dot of grid point (1, 3); add "
        "points only on missing dots"
    ]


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


def test_dots_a_fibre_crosses_are_ringed_until_deleted(analysis_widget, qtbot):
    first = _estimated(analysis_widget, qtbot)
    suspect = suspect_dots(first.asymmetry, first.assignment.valid)
    assert suspect.sum() >= 4  # the demo paper's fibres
    rings = analysis_widget.viewer.layers[SUSPECT_LAYER]
    np.testing.assert_allclose(rings.data[:, 1:], first.assignment.positions[suspect])
    node = tuple(int(v) for v in np.argwhere(suspect)[0])
    _delete_node(analysis_widget, node)
    qtbot.waitUntil(lambda: not analysis_widget.state.first.assignment.valid[node], timeout=5000)
    assert len(rings.data) == suspect.sum() - 1


def _delete_node(widget, node) -> None:
    grid = widget.viewer.layers[GRID_LAYER]
    widget.correct.start_editing()
    feats = grid.features
    k = int(np.flatnonzero((feats["grid_row"] == node[0]) & (feats["grid_col"] == node[1]))[0])
    grid.selected_data = {k}
    grid.remove_selected()


def test_corrections_are_dropped_when_the_roi_moves_to_other_dots(
    analysis_widget, qtbot, monkeypatch
):
    from napari_paperstrain.gui._qt import correct as correct_module

    warned = []
    monkeypatch.setattr(correct_module, "show_warning", warned.append)
    first = _estimated(analysis_widget, qtbot)
    state = analysis_widget.state
    _delete_node(analysis_widget, (5, 6))
    assert state.corrections.deleted == ((5, 6),)
    roi = analysis_widget.viewer.layers[ROI_LAYER]
    # A corner nudged on its own dot: the same grid, the correction stays.
    nudged = roi.data.copy()
    nudged[0, -2:] += 1.0
    roi.data = nudged
    assert state.corrections.deleted == ((5, 6),) and warned == []
    # The ROI moved in by one dot: node (5, 6) is another dot now.
    pitch = first.res_px_per_mm * state.params.pitch_mm
    centre = roi.data[:, -2:].mean(axis=0)
    moved = roi.data.copy()
    moved[:, -2:] += np.sign(centre - moved[:, -2:]) * pitch
    roi.data = moved
    assert state.corrections.is_empty()
    assert len(warned) == 1
    assert warned[0] == (
        "paperstrain: the ROI corners moved to other dots: dropped the 1 manual correction "
        "made on the old grid (corrections name grid nodes, which now lie on other dots); "
        "correct the new grid again"
    )
    assert analysis_widget.correct.status.text() == warned[0]
    # Another sequence chosen as the frames: the corrections of this one go too.
    shape = first.assignment.valid.shape
    qtbot.waitUntil(lambda: state.first.assignment.valid.shape != shape, timeout=10000)
    qtbot.waitUntil(lambda: len(analysis_widget.viewer.layers[GRID_LAYER].data) > 0, timeout=10000)
    _delete_node(analysis_widget, (2, 3))
    assert not state.corrections.is_empty()
    other = analysis_widget.viewer.add_image(np.zeros((3, 64, 64), np.float32), name="B")
    state.set_image(other)
    assert state.corrections.is_empty() and warned[-1].startswith(
        "paperstrain: the frames changed: dropped the 1 manual correction"
    )


def test_deleting_every_grid_point_and_resetting(analysis_widget, qtbot):
    from napari.utils.notifications import notification_manager

    first = _estimated(analysis_widget, qtbot)
    notes = []
    notification_manager.notification_ready.connect(notes.append)
    try:
        grid = analysis_widget.viewer.layers[GRID_LAYER]
        analysis_widget.correct.start_editing()
        grid.selected_data = set(range(len(grid.data)))
        grid.remove_selected()
        state = analysis_widget.state
        qtbot.waitUntil(lambda: not state.first.assignment.valid.any(), timeout=10000)
        assert len(grid.data) == 0
        assert (
            len(analysis_widget.viewer.layers["Empty nodes (frame 0)"].data)
            == first.assignment.valid.size
        )
        analysis_widget.correct.reset_button.click()
        qtbot.waitUntil(lambda: state.first.assignment.valid.all(), timeout=10000)
        assert len(grid.data) == first.assignment.valid.size
    finally:
        notification_manager.notification_ready.disconnect(notes.append)
    assert [n.message for n in notes] == []  # the colour cycle once raised on no points


def test_engine_messages_name_the_controls_not_the_flags(analysis_widget, qtbot):
    from napari_paperstrain.gui import in_gui_terms

    assert in_gui_terms("res_px_per_mm (--res) must be a number; give --res/--dot-mm") == (
        '"RES (px/mm)" must be a number; give "RES (px/mm)" / "Dot size (mm)"'
    )
    assert in_gui_terms("see --machine-log") == "see --machine-log"  # no control for it
    _estimated(analysis_widget, qtbot)
    analysis_widget.tune.base_m.setValue(20)  # a base of 40 pitches: longer than the grid
    status = analysis_widget.tune.status
    qtbot.waitUntil(lambda: "Base m" in status.text(), timeout=10000)
    assert '"Base m (pitches)"' in status.text() and "--" not in status.text()
