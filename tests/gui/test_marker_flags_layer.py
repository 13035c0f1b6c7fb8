"""The tracked-marker layer shows what tracking flagged: a fibre, a hidden dot, a recovery."""

from __future__ import annotations

import numpy as np
import pytest

import napari_paperstrain.engine.synth._events as synth_events
from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.engine.io import marker_flags
from napari_paperstrain.engine.track import MarkerFlag
from napari_paperstrain.gui import TRACKED_LAYER, TRACKS_LAYER
from napari_paperstrain.gui._qt.track import (
    DISTRUSTED_COLOUR,
    INVALID_COLOUR,
    RECOVERED_COLOUR,
    VALID_COLOUR,
    marker_points,
)

pytestmark = pytest.mark.gui

SPECK = synth_events.Occlusion((3, 4), (4, 5, 6), "speck")
FIBRE = synth_events.Occlusion((7, 9), (3, 4, 5), "fibre")


@pytest.fixture(scope="module")
def occluded():
    seq = synth_events.occlusion_sequence((SPECK, FIBRE), n_frames=9)
    params = Parameters(res_px_per_mm=seq.res_px_per_mm, dot_mm=seq.dot_mm)
    return analyze(seq.frames, seq.corners, params)


def _colour_of(layer, frame, node):
    feats = layer.features
    hit = (feats["frame"] == frame) & (feats["grid_row"] == node[0])
    hit &= feats["grid_col"] == node[1]
    (k,) = np.flatnonzero(hit.to_numpy())
    return tuple(layer.face_color[k]), feats.iloc[k]


def test_points_carry_the_flags_and_colour_them(tracking_widget, occluded):
    a = occluded
    track = tracking_widget.track
    track.add_layers(a)
    layer = tracking_widget.viewer.layers[TRACKED_LAYER]
    points, features = marker_points(a)
    assert list(features.columns) == [
        "frame", "grid_row", "grid_col", "valid", "flags", "zncc", "sigma_px"
    ]  # fmt: skip
    np.testing.assert_array_equal(layer.data, points)
    # The layer's flags are markers.csv's.
    f, r, c = (features[k].to_numpy() for k in ("frame", "grid_row", "grid_col"))
    np.testing.assert_array_equal(layer.features["flags"], marker_flags(a)[f, r, c])

    colour, row = _colour_of(layer, 4, FIBRE.node)  # the fibre across the dot
    assert not row["valid"] and row["flags"] & MarkerFlag.ASYMMETRIC
    np.testing.assert_allclose(colour, DISTRUSTED_COLOUR)
    colour, row = _colour_of(layer, 6, FIBRE.node)  # found again after it
    assert row["valid"] and row["flags"] & MarkerFlag.RECOVERED
    np.testing.assert_allclose(colour, RECOVERED_COLOUR)
    colour, row = _colour_of(layer, 5, SPECK.node)  # hidden by a speck
    assert not row["valid"]
    want = DISTRUSTED_COLOUR if row["flags"] & MarkerFlag.WEAK else INVALID_COLOUR
    np.testing.assert_allclose(colour, want)
    colour, row = _colour_of(layer, 5, (0, 0))  # a clean marker
    assert row["valid"] and row["flags"] == 0
    np.testing.assert_allclose(colour, VALID_COLOUR)

    # A gap is drawn between the marker's valid positions, never off the path it took.
    before, after = a.positions[2, 7, 9], a.positions[6, 7, 9]
    k = np.flatnonzero((f == 4) & (r == 7) & (c == 9))[0]
    np.testing.assert_allclose(points[k, 1:], before + (after - before) / 2, atol=1e-9)
    # Tracks follow measured positions only.
    assert len(tracking_widget.viewer.layers[TRACKS_LAYER].data) == int(a.valid.sum())
