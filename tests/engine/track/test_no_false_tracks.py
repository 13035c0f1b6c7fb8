"""Fibres beside faint dots: a node is left empty rather than given a false maximum."""

import numpy as np
import pytest

from napari_paperstrain.engine import Parameters, analyze, synth

# Dots of 0.14 pitch with fibres across a few; in frame 3 one dot fades under its fibre
# while the fibre's own maximum sits 0.39 pitch from it (found by a sweep of random
# papers: the tracking took that maximum before the gate of track._consistent).
SMALL_DOTS = synth.PaperSpec(
    shape=(351, 248), res_px_per_mm=20.7, dot_mm=0.1366, n_rows=13, n_cols=9, blur_px=1.01,
    dot_contrast=0.476, texture=0.0126, n_fibres=4, falloff=0.126, noise_sigma=0.00332,
    seed=455131,
)  # fmt: skip


@pytest.mark.parametrize("seed", [455131, 1])
@pytest.mark.parametrize("res", [None, 20.7], ids=["estimated", "given"])
def test_tracked_markers_are_on_their_dots_or_invalid(seed, res):
    spec = synth.PaperSpec(**{**SMALL_DOTS.__dict__, "seed": seed})
    seq = synth.make_sequence(spec, synth.motion_series("tensile", 9, 0.04), poisson=0.25)
    a = analyze(seq.frames, seq.corners, Parameters(res_px_per_mm=res))
    assert a.valid.shape[1:] == (spec.n_rows, spec.n_cols)
    err = np.linalg.norm(a.positions - seq.true_positions, axis=-1)
    # A fifth of a pitch: a dot with a fibre across it is biased by up to 2 px but is
    # still its dot; a false maximum (the fibre's own) is 0.3 pitch or more away.
    assert np.all(err[a.valid] < 0.2 * spec.pitch_px)
    assert a.valid.mean() > 0.95
