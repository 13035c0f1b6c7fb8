"""ISO 1924-2 properties of a synthetic curve whose strength, stiffness and TEA are known."""

import numpy as np
import pytest

from napari_paperstrain.engine import TensileError
from napari_paperstrain.engine.rig import max_sliding_slope, tensile_properties, tensile_stress_mpa

S = 1200.0  # tensile stiffness, kN/m (N/mm per unit strain)
EPS_Y, EPS_1, EPS_B = 0.004, 0.02, 0.03  # end of the linear part, hardening scale, break
B = S * EPS_1  # so that the slope is continuous at EPS_Y
WIDTH, THICK, CLAMP, GRAMMAGE = 15.0, 0.22, 180.0, 150.0


def per_width(eps):
    """F/b (N/mm): linear up to EPS_Y, then S*EPS_Y + B*tanh((eps - EPS_Y)/EPS_1)."""
    return np.where(eps <= EPS_Y, S * eps, S * EPS_Y + B * np.tanh((eps - EPS_Y) / EPS_1))


def analytic_tea():
    """1000 * integral(F/b d eps) from 0 to EPS_B, in J/m^2."""
    u = EPS_B - EPS_Y
    linear = S * EPS_Y**2 / 2
    hardening = S * EPS_Y * u + B * EPS_1 * np.log(np.cosh(u / EPS_1))
    return 1000.0 * (linear + hardening)


def curve(n=400, noise=0.0, seed=0):
    """Samples up to the break, then the tear: the force falls to nearly zero."""
    rng = np.random.default_rng(seed)
    eps = np.linspace(0, EPS_B, n)
    force = per_width(eps) * WIDTH
    tail_eps = EPS_B + np.linspace(1e-4, 1e-3, 10)
    tail_force = force[-1] * np.linspace(0.9, 0.02, 10)
    eps, force = np.concatenate([eps, tail_eps]), np.concatenate([force, tail_force])
    return force + rng.normal(0, noise, force.shape), eps


def test_exact_curve_gives_the_analytic_values():
    force, eps = curve()
    crosshead = 7.0 + 1.1 * eps * CLAMP  # the crosshead also counts jaw slip: 10 % more
    p = tensile_properties(
        force, eps, WIDTH, THICK, CLAMP, crosshead_mm=crosshead, grammage_g_m2=GRAMMAGE
    )
    strength = per_width(EPS_B)
    assert p.break_index == 399
    assert p.max_force_n == pytest.approx(strength * WIDTH, rel=1e-12)
    assert p.tensile_strength_kn_m == pytest.approx(strength, rel=1e-12)
    assert p.tensile_strength_mpa == pytest.approx(strength / THICK, rel=1e-12)
    assert p.stretch_at_break_pct == pytest.approx(100 * EPS_B, rel=1e-12)
    assert p.stretch_at_break_crosshead_pct == pytest.approx(110 * EPS_B, rel=1e-9)
    assert p.elongation_at_break_mm == pytest.approx(EPS_B * CLAMP, rel=1e-12)
    assert p.tea_j_m2 == pytest.approx(analytic_tea(), rel=1e-4)  # trapezoidal rule, 400 pts
    assert p.tea_crosshead_j_m2 == pytest.approx(1.1 * analytic_tea(), rel=1e-4)
    assert p.tensile_stiffness_kn_m == pytest.approx(S, rel=1e-9)  # a window on the line
    assert p.stiffness_window[1] * EPS_B / 399 <= EPS_Y + 1e-12
    assert p.modulus_mpa == pytest.approx(S / THICK, rel=1e-9)
    assert p.tensile_index_nm_g == pytest.approx(1000 * strength / GRAMMAGE, rel=1e-12)
    assert p.tea_index_j_g == pytest.approx(p.tea_j_m2 / GRAMMAGE)
    assert p.stiffness_index_knm_g == pytest.approx(S / GRAMMAGE, rel=1e-9)


def test_noisy_curve_within_stated_tolerances():
    # 0.05 N of force noise on a 380 N curve: strength and TEA within 0.1 %, stiffness within
    # 1 % (each window line averages the noise over 40 samples; taking the largest of them
    # biases it up by ~0.1 %). The curve still rises at the break, so the maximum stays on the
    # last sample before the tear.
    force, eps = curve(noise=0.05, seed=3)
    p = tensile_properties(force, eps, WIDTH, THICK, CLAMP)
    assert p.tensile_strength_kn_m == pytest.approx(per_width(EPS_B), rel=1e-3)
    assert p.stretch_at_break_pct == pytest.approx(100 * EPS_B, abs=1e-9)
    assert p.tea_j_m2 == pytest.approx(analytic_tea(), rel=1e-3)
    assert p.tensile_stiffness_kn_m == pytest.approx(S, rel=0.01)
    assert p.stretch_at_break_crosshead_pct is None and p.tea_crosshead_j_m2 is None


def test_break_drop_takes_the_rupture_and_nan_frames_are_skipped():
    force, eps = curve()
    force[[0, 50]] = np.nan  # frames outside the machine log
    p = tensile_properties(force, eps, WIDTH, break_drop=0.5)
    # The tail falls 0.9, 0.8, ... of the peak: the last sample at or above half of it.
    tail = force[400:] / force[399]
    assert p.break_index == 400 + int(np.flatnonzero(tail < 0.5)[0]) - 1
    assert p.stretch_at_break_pct > 100 * EPS_B
    assert p.stiffness_window[0] >= 1 and p.modulus_mpa is None
    assert tensile_properties(force, eps, WIDTH).break_index == 399


def test_stress_helper_and_sliding_slope():
    assert tensile_stress_mpa(86.5, 11.4, 0.2) == pytest.approx(86.5 / 2.28)
    assert np.allclose(tensile_stress_mpa([0, 22.8], 11.4, 0.2), [0, 10])
    x = np.array([0, 1, 2, 3, 4, 5, 6.0])
    y = np.array([0, 1, 3, 6, 7, 7.5, 8])
    slope, first = max_sliding_slope(x, y, 3)
    assert (slope, first) == (pytest.approx(2.5), 1)
    assert np.isnan(max_sliding_slope(np.zeros(5), y[:5], 3)[0])


def test_bad_inputs_are_one_line_errors():
    force, eps = curve()
    for call in (
        lambda: tensile_properties(force, eps[:-1], WIDTH),
        lambda: tensile_properties(force, eps, 0.0),
        lambda: tensile_properties(-force, eps, WIDTH),
        lambda: tensile_properties(force[:2], eps[:2], WIDTH),
        lambda: tensile_properties(force, eps, WIDTH, break_drop=1.5),
        lambda: tensile_stress_mpa(force, WIDTH, -1),
    ):
        with pytest.raises(TensileError) as info:
            call()
        assert "\n" not in str(info.value)
