"""The full-size speed paths give the same results as the paths they shortcut (issue 7).

Tolerances: where only the float32 summation order differs, one rounding (grey
conversion) or 1e-5 of a unit response (the one-point filter, a sum of ~8000 terms);
1e-5 px where Newton's method starts from another point of the same basin (its stopping
rule leaves ~1e-5 px).
"""

from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

import napari_paperstrain.engine.io._decode as _decode
from napari_paperstrain.engine import FrameError, Parameters, setup_first_frame, synth
from napari_paperstrain.engine.detect import dot_kernel, filter_at, filter_dots, refine_subpixel
from napari_paperstrain.engine.io import FrameSequence, prefetch
from napari_paperstrain.engine.track import Tracker, match_frame, refine_confirmed


def test_filter_at_matches_the_filtered_image_inside_and_at_the_border():
    rng = np.random.default_rng(3)
    image = rng.random((120, 150)).astype(np.float32)
    kernel = dot_kernel(30.0, 0.25)
    full = filter_dots(image, kernel)
    inside = np.array([[60, 70], [40, 100]])
    border = np.array([[0, 0], [119, 149], [3, 75]])
    for points in (inside, border):
        np.testing.assert_allclose(
            filter_at(image, points, kernel), full[tuple(points.T)], atol=1e-5
        )


@pytest.mark.parametrize("shape", [(7, 5), (300, 1001)])
def test_blockwise_raw_grey_equals_the_whole_frame_conversion(shape):
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 65536, (*shape, 3), dtype=np.uint16)
    expected = _decode._to_grey(rgb, None)
    np.testing.assert_allclose(_decode._rgb16_to_grey(rgb), expected, rtol=0, atol=2e-7)


def test_prefetch_keeps_order_and_raises_at_the_bad_frame(tmp_path):
    paths = []
    for i in range(4):
        path = tmp_path / f"f{i}.png"
        Image.fromarray(
            np.full((6, 8), 10 * (i + 1), np.uint8) + np.eye(6, 8, dtype=np.uint8)
        ).save(path)
        paths.append(path)
    (tmp_path / "f2.png").write_bytes(b"not a png")
    seq = FrameSequence(paths)
    got = []
    with pytest.raises(FrameError, match=r"f2\.png"):
        for frame in prefetch(seq, start=1):
            got.append(frame[0, 1])
    assert got == [pytest.approx(20 / 255)]
    frames = [np.full((2, 2), float(i)) for i in range(5)]
    assert [f[0, 0] for f in prefetch(frames, start=2, ahead=2)] == [2.0, 3.0, 4.0]
    stream = prefetch(frames)
    next(stream)
    stream.close()  # a consumer that stops early leaves no thread behind


def _tracked(n_frames: int = 4):
    """A smooth tensile sequence, its Tracker after frame 0 and the scale arguments."""
    spec = synth.PaperSpec(shape=(300, 380), res_px_per_mm=24.0, n_rows=9, n_cols=12, seed=2)
    spec = replace(spec, texture=0.015, noise_sigma=0.002)
    seq = synth.make_sequence(spec, synth.motion_series("tensile", n_frames, 0.01))
    params = Parameters(res_px_per_mm=seq.res_px_per_mm, dot_mm=seq.dot_mm)
    first = setup_first_frame(seq.frames[0], seq.corners, params)
    tracker = Tracker.from_first_frame(first, params.pitch_mm, seq.frames[0])
    return seq, first, tracker, (seq.res_px_per_mm, seq.dot_mm, seq.pitch_mm)


def test_refining_from_the_prediction_equals_the_full_search_on_a_smooth_sequence():
    seq, first, tracker, _ = _tracked()
    for frame in seq.frames[1:]:
        pred = tracker.predict()
        pos, ok, strength = refine_confirmed(
            frame, pred, first.strength.ravel(), dots=tracker.dots
        )
        full = match_frame(frame, pred, dots=tracker.dots, grid_shape=tracker.shape)
        assert ok.all() and np.isfinite(full.positions).all() and full.registration is None
        np.testing.assert_allclose(pos, full.positions, atol=1e-5)
        np.testing.assert_allclose(strength, full.strength, rtol=1e-3)
        tracker.step(frame)
    assert tracker.report.paths[1:] == ["fast"] * (len(seq.frames) - 1)


def test_refining_from_the_prediction_leaves_jumps_and_hidden_dots_to_a_search():
    seq, first, tracker, _ = _tracked()
    pred = tracker.predict()
    reference = first.strength.ravel()
    jumped = np.roll(seq.frames[1], (0, int(0.3 * seq.spec.pitch_px)), axis=(0, 1))
    assert not refine_confirmed(jumped, pred, reference, dots=tracker.dots)[1].any()
    hidden = seq.frames[1].copy()
    y, x = np.round(seq.true_positions[1, 4, 5]).astype(int)
    r = int(np.ceil(seq.spec.dot_radius_px)) + 2
    hidden[y - r : y + r + 1, x - r : x + r + 1] = seq.spec.paper_level  # dust over one dot
    ok = refine_confirmed(hidden, pred, reference, dots=tracker.dots)[1].reshape(tracker.shape)
    assert not ok[4, 5] and ok.sum() == ok.size - 1


def test_refinement_reaches_the_same_centre_from_any_start_in_the_basin():
    spec = synth.PaperSpec(texture=0.02, seed=4)
    image = synth.render_frame(spec)
    truth = synth.grid_centres(spec).reshape(-1, 2)
    radius = spec.dot_radius_px
    a, ok_a, _ = refine_subpixel(image, np.round(truth), radius, spec.pitch_px)
    b, ok_b, _ = refine_subpixel(image, truth + 0.3 * radius, radius, spec.pitch_px)
    assert ok_a.all() and ok_b.all()
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_a_dot_template_is_built_once_per_size():
    # Building one costs ~0.1 s (tables of the pixel integral); every frame refines with
    # it. Not cached (a decorator once slid onto the function above), analysis ran 8x
    # slower: 3.0 s instead of 0.37 s for the demo.
    from napari_paperstrain.engine.detect import DotTemplate

    assert DotTemplate.for_dot(2.6, 22.0) is DotTemplate.for_dot(2.6, 22.0)
