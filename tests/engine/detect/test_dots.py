"""The eq. 3 filter and the sub-pixel estimator on single frames."""

import numpy as np
import pytest

import napari_paperstrain.engine.detect._dots as dots
from napari_paperstrain.engine import synth


def test_dot_kernel_is_zero_dc_and_shaped_like_eq3():
    k = dots.dot_kernel(100.0, 0.2)
    assert k.shape == (41, 41)
    assert abs(k.sum()) < 1e-9
    assert k[20, 20] > 0  # positive in the dot
    assert k[20, 20 + 15] < 0  # negative in the ring between 0.1 and 0.2 mm
    assert k[0, 0] == 0  # nothing beyond the second zero


def test_filter_turns_dark_dots_into_maxima_and_ignores_brightness():
    spec = synth.PaperSpec(texture=0.0)
    img = synth.render_frame(spec)
    k = dots.dot_kernel(spec.res_px_per_mm, spec.dot_mm)
    r1 = dots.filter_dots(img, k)
    r2 = dots.filter_dots(img + 0.1, k)
    centre = np.round(synth.grid_centres(spec)[3, 4]).astype(int)
    assert r1[tuple(centre)] > 0.5 * r1.max()
    # Zero DC: a brightness change does not change the response (away from the border).
    np.testing.assert_allclose(r1[40:-40, 40:-40], r2[40:-40, 40:-40], atol=1e-5)


@pytest.mark.parametrize("dot_fraction", [0.1, 0.2, 0.4, 0.6])
def test_refine_subpixel_is_unbiased_at_every_phase(dot_fraction):
    # Noise-free dots at 40 sub-pixel phases: no pixel locking above 0.001 px.
    rng = np.random.default_rng(11)
    spec = synth.PaperSpec(
        shape=(200, 200),
        res_px_per_mm=31.7,
        dot_mm=dot_fraction,
        n_rows=4,
        n_cols=4,
        texture=0.0,
    )
    errors = []
    for _ in range(10):
        offset = rng.uniform(-0.5, 0.5, 2)
        motion = synth.Motion(np.eye(2), offset)
        img = synth.render_frame(spec, motion)
        truth = motion.apply(synth.grid_centres(spec).reshape(-1, 2), synth.image_centre(spec))
        pos, ok, _ = dots.refine_subpixel(img, np.round(truth), spec.dot_radius_px, spec.pitch_px)
        assert ok.all()
        errors.append(pos - truth)
    assert np.abs(errors).max() < 1e-3


@pytest.mark.parametrize("start_px", [0.02, 0.08, 0.6])
def test_keeping_the_hessian_changes_no_centre(start_px, monkeypatch):
    """The Hessian kept after a short step only saves work: the same fixed points."""
    import napari_paperstrain.engine.detect._subpixel as subpixel

    rng = np.random.default_rng(5)
    spec = synth.PaperSpec(shape=(240, 240), res_px_per_mm=31.7, n_rows=5, n_cols=5)
    img = synth.render_frame(spec)
    truth = synth.grid_centres(spec).reshape(-1, 2)
    start = truth + rng.normal(0, start_px, truth.shape)
    kept, ok_kept, st_kept = dots.refine_subpixel(img, start, spec.dot_radius_px, spec.pitch_px)
    monkeypatch.setattr(subpixel, "_KEEP_HESSIAN_STEP", 0.0)  # a fresh Hessian every step
    fresh, ok_fresh, st_fresh = dots.refine_subpixel(img, start, spec.dot_radius_px, spec.pitch_px)
    assert ok_kept.all() and ok_fresh.all()
    # Both stop within the stopping rule's ~1e-5 px of the same maximum.
    np.testing.assert_allclose(kept, fresh, atol=2e-5)
    np.testing.assert_allclose(st_kept, st_fresh, rtol=1e-3)


def test_refine_subpixel_ignores_a_linear_illumination_gradient():
    spec = synth.PaperSpec(shape=(200, 200), res_px_per_mm=30.0, n_rows=4, n_cols=4, texture=0.0)
    img = synth.render_frame(spec).astype(float)
    yy, xx = np.mgrid[0:200, 0:200]
    ramp = img + 0.002 * yy - 0.001 * xx
    truth = synth.grid_centres(spec).reshape(-1, 2)
    p0, _, _ = dots.refine_subpixel(img, np.round(truth), spec.dot_radius_px, spec.pitch_px)
    p1, _, _ = dots.refine_subpixel(ramp, np.round(truth), spec.dot_radius_px, spec.pitch_px)
    assert np.abs(p1 - p0).max() < 2e-4


def test_detect_dots_finds_every_dot_and_rejects_fibres():
    spec = synth.PaperSpec(n_fibres=25, texture=0.02, seed=5)
    img = synth.render_frame(spec)
    det = dots.detect_dots(img, spec.res_px_per_mm, spec.dot_mm)
    truth = synth.grid_centres(spec).reshape(-1, 2)
    d = np.linalg.norm(det.positions[:, None] - truth[None], axis=-1)
    # Every dot is found; a fibre lying across a dot pulls its centre (the paper's
    # stated limit), so only the dots clear of fibres are held to 0.15 px. False
    # detections are allowed (the grid drops them) but fewer than one per four dots.
    nearest = d.min(axis=0)
    assert (nearest < 2.0).all()
    assert np.mean(nearest < 0.15) >= 0.85
    assert len(det.positions) < 1.25 * len(truth)


def test_refine_flags_points_far_from_any_dot():
    spec = synth.PaperSpec(texture=0.0)
    img = synth.render_frame(spec)
    start = synth.grid_centres(spec)[2, 2] + 0.5 * spec.pitch_px
    pos, ok, _ = dots.refine_subpixel(img, start[None], spec.dot_radius_px, spec.pitch_px)
    assert not ok[0] and np.isnan(pos).all()
