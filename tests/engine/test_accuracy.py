"""Accuracy on generated sequences with known motion (issue: Table 1, CRB, tensile test).

Tolerances are the issue's targets: std of the displacement error <= 0.002 px as the
mean over frames and <= 0.004 px at most; noisy sequences within 1.3 x the Cramér-Rao
bound; mean strains within 20 microstrain and Poisson's ratio within 0.005 at >= 1 %.
Tighter regression bounds, from measured values, are commented where they are set.
"""

from dataclasses import replace

import numpy as np
import pytest

import napari_paperstrain.engine.synth._verify as verify
from napari_paperstrain.engine import Parameters, analyze, synth

# Regression bounds (px) per Table 1 case on (mean, max) std, below the targets:
# about 3x the values measured 2026-12 (5 frames, worse of x and y); where 3x would
# exceed a target, the target is the bound.
TABLE1_REGRESSION = {
    "Vertical translation": (7e-5, 1.5e-4),  # measured 2.4e-5, 4.6e-5
    "Translation at an angle": (2.5e-4, 4e-4),  # measured 8.2e-5, 1.22e-4
    "Rotation": (0.002, 0.004),  # measured 0.00081, 0.00129: the targets
    "Scaling in one direction": (0.002, 0.004),  # measured 0.00137, 0.00218: the targets
    "Shear": (0.002, 0.004),  # measured 0.00088, 0.00141: the targets
}


@pytest.mark.parametrize(("label", "kind", "amount"), verify.CASES)
def test_table1_noise_free(label, kind, amount):
    row = verify.run_case(label, kind, amount, n_frames=5)
    assert row.lost == 0
    assert row.markers == verify.VERIFY_SPEC.n_rows * verify.VERIFY_SPEC.n_cols
    mean_std, max_std = max(row.mean_std_x, row.mean_std_y), max(row.max_std_x, row.max_std_y)
    assert mean_std <= 0.002 and max_std <= 0.004  # the targets
    mean_bound, max_bound = TABLE1_REGRESSION[label]
    assert mean_std <= mean_bound and max_std <= max_bound, f"{mean_std:.2e}, {max_std:.2e}"


@pytest.mark.parametrize(("kind", "amount"), [("translation_angle", 15.0), ("scaling", 0.03)])
def test_table1_with_estimated_resolution(kind, amount):
    # Without --res and --dot-mm every dot is still tracked, at the same accuracy.
    row = verify.run_case(kind, kind, amount, n_frames=4, give_res=False)
    assert row.lost == 0
    assert row.markers == verify.VERIFY_SPEC.n_rows * verify.VERIFY_SPEC.n_cols
    assert max(row.max_std_x, row.max_std_y) <= 0.004


def test_noisy_translation_near_cramer_rao_bound():
    spec = replace(verify.VERIFY_SPEC, texture=0.0, falloff=0.0, noise_sigma=0.02)
    row = verify.run_case("noisy", "translation", 2.0, spec, n_frames=5)
    assert row.lost == 0
    assert 1.0 <= row.crb_ratio <= 1.3


def test_tensile_demo_strains_and_poisson():
    seq = synth.demo_sequence()
    a = analyze(seq.frames, seq.corners, Parameters(pitch_mm=seq.pitch_mm))
    n_nodes = seq.spec.n_rows * seq.spec.n_cols
    assert a.valid.all() and a.valid.shape[1:] == (seq.spec.n_rows, seq.spec.n_cols)
    assert a.valid[0].sum() == n_nodes
    np.testing.assert_allclose(a.strain.mean_y, seq.true_strain_y, atol=20e-6)
    np.testing.assert_allclose(a.strain.mean_x, seq.true_strain_x, atol=20e-6)
    big = seq.true_strain_y >= 0.01
    # The target; measured 0.0011 (2026-12), so it is also a 5x regression bound.
    np.testing.assert_allclose(a.poisson[big], 0.25, atol=0.005)
    assert abs(a.fit.intercept - 0.25) < 0.003  # measured 0.0008 (2026-12); ~4x margin
    # Bottom row: 0.25 * strain * pitch of slip by construction of the demo motion.
    np.testing.assert_allclose(a.slip_mm, 0.25 * seq.true_strain_y * seq.pitch_mm, atol=2e-4)
    # RES from the grid within 0.1 %, dot size estimated within 15 %.
    assert abs(a.scale_px_per_mm / seq.res_px_per_mm - 1) < 1e-3
    assert abs(a.first.dot_mm / seq.dot_mm - 1) < 0.15


def test_verification_from_a_given_image():
    # The section 2.4 route on a photograph: here one rendered frame stands in for it.
    spec = synth.PaperSpec(texture=0.015, blur_px=1.2)
    image = synth.render_frame(spec)
    g = synth.grid_centres(spec)
    corners = np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]])
    params = Parameters(res_px_per_mm=spec.res_px_per_mm, dot_mm=spec.dot_mm)
    row = verify.run_image_case(image, corners, "angle", "translation_angle", 15.0, params, 4)
    assert row.lost == 0 and row.markers == spec.n_rows * spec.n_cols
    assert max(row.mean_std_x, row.mean_std_y) <= 0.002
