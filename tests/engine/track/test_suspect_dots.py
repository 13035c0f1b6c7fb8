"""Warnings on the imaging: first-frame dots crossed by a fibre (tracking cannot flag
them), and dots too crowded for the sub-pixel template.

A fibre printed over a dot from the first frame on moves with it, so the tracker's
asymmetry check (growth since frame 0) never fires; yet it pulls the centre by tenths of
a pixel. The demo paper carries such fibres (``synth.demo_sequence``, 30 fibres).
"""

from __future__ import annotations

import numpy as np
import pytest

from napari_paperstrain.engine import Parameters, analyze, setup_first_frame, synth
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import analysis_warnings
from napari_paperstrain.engine.track import suspect_dots, suspect_unplaced


@pytest.fixture(scope="module")
def demo():
    return synth.demo_sequence(n_frames=7)


def _errors(a, seq):
    """Per node: error of frame 0's position, and the largest displacement error, px."""
    t = seq.true_positions
    static = np.linalg.norm(a.positions[0] - t[0], axis=-1)
    moved = np.linalg.norm((a.positions - a.positions[0]) - (t - t[0]), axis=-1)
    # A deleted node is NaN in every frame: its largest error is NaN, with no warning.
    seen = np.isfinite(moved).any(axis=0)
    worst = np.full(moved.shape[1:], np.nan)
    worst[seen] = np.nanmax(moved[:, seen], axis=0)
    return static, worst


def test_the_dots_a_fibre_crosses_are_named_and_deleting_them_mends_the_worst(demo):
    # The dot template's weakness: the default subset correlation is checked below.
    params = Parameters(pitch_mm=demo.pitch_mm, refine="dots")
    a = analyze(demo.frames, demo.corners, params)
    suspect = suspect_dots(a.first.asymmetry, a.first.assignment.valid)
    static, moved = _errors(a, demo)
    # The named dots are exactly those the fibres pull by more than 0.2 px in frame 0
    # (0.21 to 0.78 px); the others are within 0.16 px (noise 0.01 and texture).
    assert 4 <= suspect.sum() <= 12
    assert static[suspect].min() > 0.2 > static[~suspect & a.valid[0]].max()
    assert not (a.tracking.flags[:, suspect] & 4).any()  # never ASYMMETRIC: hence this
    (note,) = [n for n in analysis_warnings(a) if "crossed by a fibre" in n]
    r, c = np.argwhere(suspect)[0]
    assert f"({r}, {c})" in note and "\n" not in note
    # Deleted, as the warning asks, they take the worst displacement error with them.
    deleted = Corrections(deleted=tuple(map(tuple, np.argwhere(suspect).tolist())))
    b = analyze(demo.frames, demo.corners, params, deleted)
    _, after = _errors(b, demo)
    assert np.nanmax(after) < 0.05 < np.nanmax(moved)
    assert not [n for n in analysis_warnings(b) if "crossed by a fibre" in n]


def test_subset_correlation_tracks_the_dots_a_fibre_crosses(demo):
    # The fibre is part of the marker's subset from frame 0 on, so it moves with it:
    # measured 0.029 px worst displacement error on the crossed dots (0.092 with the dot
    # template), 0.026 px on the others. Frame 0's positions are the template's still.
    a = analyze(demo.frames, demo.corners, Parameters(pitch_mm=demo.pitch_mm))
    suspect = suspect_dots(a.first.asymmetry, a.first.assignment.valid)
    _, moved = _errors(a, demo)
    assert suspect.sum() >= 4
    assert np.nanmax(moved[suspect]) < 0.05
    assert np.nanmax(moved[suspect]) < 1.5 * np.nanmax(moved[~suspect])


def test_paper_without_fibres_has_no_suspect_dot():
    spec = synth.PaperSpec(shape=(420, 360), res_px_per_mm=22.0, dot_mm=0.25, n_rows=15,
                           n_cols=12, blur_px=0.9, texture=0.015, n_fibres=0, seed=3)  # fmt: skip
    seq = synth.make_sequence(spec, [synth.Motion(np.eye(2))])
    first = setup_first_frame(seq.frames[0], seq.corners, Parameters())
    assert np.isfinite(first.asymmetry[first.assignment.valid]).all()
    assert not suspect_dots(first.asymmetry, first.assignment.valid).any()


def test_suspect_dots_rule():
    asym = np.full((4, 5), 0.01)
    valid = np.ones((4, 5), bool)
    asym[1, 1], asym[2, 3], asym[0, 4] = 0.2, 0.04, np.nan  # fibre, a little above, none
    valid[0, 4] = False
    got = suspect_dots(asym, valid)
    assert np.argwhere(got).tolist() == [[1, 1]]  # 0.04 < 0.05: the floor
    assert not suspect_dots(asym, np.zeros_like(valid)).any()
    # A node the user placed by hand is not named again; no asymmetry, no suspect.
    assert not suspect_unplaced(asym, valid, [(1, 1)]).any()
    assert suspect_unplaced(asym, valid).tolist() == got.tolist()
    assert not suspect_unplaced(None, valid).any()


def test_crowded_dots_are_a_warning():
    """Dots 4.5 px across, 10 px apart: the template's reach is cut by the neighbours."""
    spec = synth.PaperSpec(shape=(200, 220), res_px_per_mm=10.0, dot_mm=0.45, n_rows=14,
                           n_cols=16, blur_px=1.0, texture=0.0, seed=2)  # fmt: skip
    motions = [synth.Motion(np.eye(2)), synth.Motion(np.diag([1.01, 0.997]))]
    seq = synth.make_sequence(spec, motions)
    a = analyze(seq.frames, seq.corners, Parameters(res_px_per_mm=10.0, dot_mm=0.45))
    (note,) = [w for w in analysis_warnings(a) if "crowded" in w]
    assert note.startswith("the dots are crowded: 4.5 px dots 10.0 px apart leave the")
    # The paper's own set-up (the demo: 5.5 px dots 22 px apart) is roomy.
    demo = synth.demo_sequence(n_frames=2)
    roomy = analyze(demo.frames, demo.corners, Parameters())
    assert not [w for w in analysis_warnings(roomy) if "crowded" in w]
