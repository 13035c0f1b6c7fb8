"""IC-GN subset correlation (engine/track/_correlation.py) on independently rendered paper.

The sequences come from ``tests/_paper_render.py`` (physics of paper, toner, optics and
sensor; no engine code), seeded; each marker's truth is its printed dot's centre. The
score is the engine's (Table 1 of the paper): per frame, the std over markers of the
displacement error, then its mean (and max) over frames, the worse of row and col.
Tolerances are the issue's; each states what was measured (2026-12, numba 0.60).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/: _paper_render

from _paper_render import (
    Deformation,
    PaperScene,
    crb_displacement,
    render,
    sensor_noise,
    with_noise,
)
from napari_paperstrain.engine.track._correlation import (
    correlate_sequence,
    correlate_subsets,
    spline_coefficients,
    subset_geometry,
)

#: Small scenes keep the file fast: 4 x 5 markers, 12 px dots at 60 px/mm, 3 x 3 sub-samples.
SCENE = PaperScene(n_rows=4, n_cols=5, res_px_per_mm=60.0, dot_mm=0.2, supersample=3, seed=3)
HALF, STEP = subset_geometry(SCENE.pitch_px)


def _track(seq, **kw):
    """Displacement errors (F, K, 2) of IC-GN seeded at frame 0's truth, and the result."""
    c0 = seq.truth[0].reshape(-1, 2)
    res = correlate_sequence(seq.frames, c0, subset_half=HALF, step=STEP, **kw)
    truth = seq.truth.reshape(len(seq.frames), -1, 2)
    return (res.positions - c0) - (truth - c0), res


def _std_stats(err):
    """(mean over frames, max over frames) of the std over markers, worse axis."""
    std = err[1:].std(axis=1)
    return float(std.mean(axis=0).max()), float(std.max())


@pytest.fixture(scope="module")
def rigid():
    return {
        "shift": render(SCENE, Deformation(shift=(2.0, 1.3)), n_frames=3),
        "rotation": render(SCENE, Deformation(rotation_deg=2.0), n_frames=3),
    }


@pytest.mark.parametrize("kind", ["shift", "rotation"])
def test_rigid_motion_noise_free(rigid, kind):
    err, res = _track(rigid[kind])
    assert res.converged.all()
    mean_std, max_std = _std_stats(err)
    # Measured (mean / max over frames): shift 8.4e-5 / 1.1e-4, rotation 9.2e-5 / 1.0e-4
    # (optics blur 1.0 px; a sharper 0.8 px gave 2.8e-4 / 3.6e-4 for the rotation on
    # another scene: the sensor's aliasing grows).
    assert max_std <= 3e-4, (mean_std, max_std)
    # The subsets follow the rotation: their warps hold it.
    if kind == "rotation":
        a = np.deg2rad(2.0)
        np.testing.assert_allclose(res.warps[-1, :, 1, 0], np.sin(a), atol=2e-3)


@pytest.mark.parametrize(
    "deformation",
    [Deformation(stretch=0.03, poisson=0.3), Deformation(shear=0.03)],
    ids=["stretch", "shear"],
)
def test_stretch_and_shear_noise_free(deformation):
    seq = render(SCENE, deformation, n_frames=3)
    err, res = _track(seq)
    assert res.converged.all()
    mean_std, max_std = _std_stats(err)
    # Measured: stretch 5.2e-4 / 6.0e-4, shear 3.6e-4 / 4.5e-4 (the issue: 0.001 / 0.002).
    assert mean_std <= 0.001 and max_std <= 0.002, (mean_std, max_std)


def test_noisy_shift_within_cramer_rao_bound():
    # One rendered scene, eight noise realisations: 20 markers x 2 frames x 2 axes x 8,
    # so that the ratio's sampling scatter (about +-3 %) stays well inside the margins.
    scene = with_noise(SCENE)
    seq = render(scene, Deformation(shift=(1.5, -0.7)), n_frames=3)
    crb = np.stack([crb_displacement(seq, HALF, f).reshape(-1, 2) for f in (1, 2)])
    bound = np.sqrt(np.mean(crb**2))
    model = (1 / scene.full_well, scene.read_noise**2)
    errs, sigmas, plain = [], [], []
    for seed in range(8):
        seq.frames = sensor_noise(scene, seq.clean, seed)
        err, res = _track(seq, noise_model=model)
        assert res.converged.all()
        errs.append(err[1:])
        sigmas.append(res.sigma[1:])
        plain.append(_track(seq)[0][1:])
    ratio = np.sqrt(np.mean(np.square(errs))) / bound
    # Measured 1.04 (bound 0.0062 px) with the sensor's noise model weighting the
    # pixels. The issue asks for 1.15 at most; below 0.9 the bound would be wrong.
    assert 0.9 <= ratio <= 1.15, ratio
    # Equal weights (no noise model) lose on signal-dependent noise: measured 1.14.
    assert 0.9 <= np.sqrt(np.mean(np.square(plain))) / bound <= 1.25
    # The reported std describes the errors (measured 0.94 x their RMS).
    sig = np.sqrt(np.mean(np.square(sigmas))) / bound
    assert 0.85 <= sig / ratio <= 1.15, (sig, ratio)


def test_fibre_across_a_dot_is_tracked_like_the_others():
    node = (1, 2)
    scene = replace(SCENE, fibre_nodes=(node,), dark_fibres=0, seed=5)
    seq = render(scene, Deformation(stretch=0.03), n_frames=3)
    err, res = _track(seq)
    assert res.converged.all()
    dev = np.hypot(*np.moveaxis(err[1:] - err[1:].mean(axis=1, keepdims=True), -1, 0))
    k = node[0] * scene.n_cols + node[1]
    others = np.delete(dev, k, axis=1)
    # Measured: the fibre's marker 1.0e-4, 3.2e-4 px; the others at most 9.3e-4, 1.4e-3.
    assert np.all(dev[:, k] <= others.max(axis=1)), (dev[:, k], others.max(axis=1))
    assert dev[:, k].max() <= 0.001


def test_interpolation_bias_over_a_pixel_of_shift():
    # A shift swept over one pixel in 1/3 px steps (both axes): the mean error over the
    # markers against the sub-pixel phase is the interpolation's bias (sensor aliasing
    # included: both come with a sampled image).
    shift = 1.0
    seq = render(SCENE, Deformation(shift=(shift, 0.6 * shift)), n_frames=4)
    err, res = _track(seq)
    assert res.converged.all()
    bias = np.abs(err[1:].mean(axis=1))
    # Measured at most 2.4e-4 px (the issue: below 5e-4).
    assert bias.max() < 5e-4, bias


def test_reference_update_composes_the_warps():
    # 12 % stretch in 4 steps of 3 %: updating the reference every 5 % of strain must
    # give the markers where the frame-0 reference puts them (the update re-cuts the
    # subsets around the moved markers and composes their warps with the new ones).
    seq = render(SCENE, Deformation(stretch=0.12, poisson=0.4), n_frames=5)
    _, res = _track(seq)
    err_up, res_up = _track(seq, update_strain=0.05)
    assert res_up.reference_frames == [0, 2] and res.reference_frames == [0]
    assert res_up.converged.all() and res.converged.all()
    # Measured: at most 9.2e-4 px apart, gradients 4.4e-4 apart (the new reference brings
    # its own sampling errors); a wrong composition would be off by pixels.
    np.testing.assert_allclose(res_up.positions, res.positions, atol=0.002)
    np.testing.assert_allclose(res_up.warps[..., :2], res.warps[..., :2], atol=0.001)
    # Measured 0.0018 / 0.0029 (0.0019 / 0.0032 without updates; the row std grows with
    # the strain, mostly from the illumination fall-off the markers cross: 0.0019 at
    # 12 % in one step without it).
    mean_std, max_std = _std_stats(err_up)
    assert max_std <= 0.005, (mean_std, max_std)


def test_subset_off_the_image_is_not_converged(rigid):
    img = rigid["shift"].frames[0]
    centres = np.array([[3.0, 3.0], [img.shape[0] / 2, img.shape[1] / 2]])
    res = correlate_subsets(img, img, centres, subset_half=HALF)
    assert not res.converged[0] and np.isnan(res.positions[0]).all()
    assert res.converged[1]
    np.testing.assert_allclose(res.positions[1], centres[1], atol=1e-6)
    assert res.zncc[1] == pytest.approx(1.0)


def test_bad_arguments():
    img = np.zeros((50, 50))
    with pytest.raises(ValueError, match="one shape"):
        correlate_subsets(img, img[:40], np.zeros((1, 2)), subset_half=5)
    with pytest.raises(ValueError, match="initial warps"):
        correlate_subsets(img, img, np.zeros((2, 2)), subset_half=5, initial_warps=np.zeros(3))
    with pytest.raises(ValueError, match="subset half"):
        correlate_subsets(img, img, np.zeros((1, 2)), subset_half=1)


def test_subset_geometry_rule():
    assert subset_geometry(60.0) == (24, 1)  # 0.8 pitch: 49 px, every pixel
    half, step = subset_geometry(174.0)  # 26 MP frames: 139 px, sampled every 2 px
    assert half == 70 and step == 2


@pytest.mark.parametrize("shape", [(61, 61), (97, 203), (300, 70), (8, 90)])
def test_spline_coefficients_equal_scipy_prefilter(shape):
    from scipy import ndimage as ndi

    img = np.random.default_rng(7).uniform(0.0, 60000.0, shape)
    ref = ndi.spline_filter(img, order=3, mode="mirror")
    # Measured: 3e-15 relative to the largest value (the truncated mirror start adds
    # 7e-18); the small shape takes scipy's own path.
    assert np.abs(spline_coefficients(img) - ref).max() <= 1e-12 * np.abs(ref).max()
    assert spline_coefficients(img.astype(np.float32)).dtype == np.float64
