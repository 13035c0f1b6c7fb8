"""ISO 1924-2 properties of a synchronised test do not depend on the camera's frame rate.

The machine logs 100 samples a second of a paper-like curve (linear, then hardening: the
curve of test_tensile.py) at constant crosshead speed; the optical strain is the
crosshead's less a seating of the jaws that saturates (so it is not proportional to the
crosshead); the camera sees it at 1, 2 or 10 frames a second, the break between frames.
Force, crosshead and their maximum come from the log at its own rate, the strain of the
frames interpolated onto the log's samples.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from _uniform import uniform_analysis
from napari_paperstrain.engine.io import MachineLog, read_machine_log
from napari_paperstrain.engine.rig import (
    RigResult,
    force_at,
    log_tensile_properties,
    tensile_properties,
    with_machine_log,
)

S, EPS_Y, EPS_1, EPS_B = 1200.0, 0.004, 0.02, 0.03  # kN/m; linear end, hardening, break
WIDTH, CLAMP = 15.0, 100.0
RATE, START, DT = 0.001, 2.0, 1.0  # strain/s, machine time of the start (s), shift (s)


def per_width(eps):
    b = S * EPS_1
    return np.where(eps <= EPS_Y, S * eps, S * EPS_Y + b * np.tanh((eps - EPS_Y) / EPS_1))


SLIP, SLIP_EPS = 0.0015, 0.004  # the jaws' seating: crosshead strain the paper never sees


def crosshead_strain(machine_t):
    """Crosshead travel over the clamp length: still, then RATE per s."""
    return RATE * np.clip(machine_t - START, 0.0, None)


def strain_at(machine_t):
    """The optical strain: the crosshead's less a seating that saturates, so that the
    strain is not proportional to the crosshead and no interpolation is exact."""
    e = crosshead_strain(machine_t)
    return e - SLIP * (1 - np.exp(-e / SLIP_EPS))


# The break: the optical strain reaches EPS_B (fixed point; the seating is saturated there).
BREAK_T = START + (EPS_B + SLIP) / RATE
BREAK_T = START + (EPS_B + SLIP * (1 - np.exp(-(BREAK_T - START) * RATE / SLIP_EPS))) / RATE


def machine_log() -> MachineLog:
    mt = np.arange(0.0, BREAK_T + 3.0, 0.01)
    eps = strain_at(mt)
    force = WIDTH * per_width(np.minimum(eps, EPS_B))
    torn = eps > EPS_B
    force[torn] *= np.exp(-(eps[torn] - EPS_B) / 2e-4)  # the tear within a fraction of a s
    return MachineLog(time_s=mt, force_n=force, crosshead_mm=7.0 + crosshead_strain(mt) * CLAMP)


def rig_at(fps: float) -> RigResult:
    n = int((BREAK_T + 2.0) * fps)
    t = np.arange(n) / fps
    eps = strain_at(np.minimum(t + DT, BREAK_T + 2.0))
    return RigResult(uniform_analysis(eps - eps[0]), time_s=t, time_source="interval")


@pytest.fixture(scope="module")
def at_rates():
    log = machine_log()
    return log, {
        fps: with_machine_log(
            rig_at(fps), log, time_shift_s=DT, width_mm=WIDTH, clamp_length_mm=CLAMP
        )
        for fps in (1.0, 2.0, 10.0)
    }


KEYS = ("max_force_n", "tensile_stiffness_kn_m", "tea_j_m2", "stretch_at_break_pct",
        "tea_crosshead_j_m2", "stretch_at_break_crosshead_pct")  # fmt: skip


def test_properties_are_the_same_at_1_2_and_10_frames_a_second(at_rates):
    log, rigs = at_rates
    ref = rigs[10.0].tensile
    for fps, rig in rigs.items():
        for key in KEYS:
            # Measured at 1 frame/s against 10: stiffness +0.22 %, the others within 0.01 %.
            assert getattr(rig.tensile, key) == pytest.approx(getattr(ref, key), rel=5e-3), (
                fps,
                key,
            )
    # And equal to the curve's own values: the log's maximum and its stiffness.
    p = ref
    # The log's largest sample, within one sample (0.01 s) before the break.
    assert p.max_force_n == pytest.approx(log.force_n.max(), rel=1e-12)
    assert p.max_force_n == pytest.approx(WIDTH * per_width(EPS_B), rel=2e-4)
    assert p.tensile_stiffness_kn_m == pytest.approx(S, rel=5e-3)
    assert p.stretch_at_break_pct == pytest.approx(100 * EPS_B, rel=5e-3)
    u = EPS_B - EPS_Y
    tea = S * EPS_Y**2 / 2 + S * EPS_Y * u + S * EPS_1**2 * np.log(np.cosh(u / EPS_1))
    assert p.tea_j_m2 == pytest.approx(1000 * tea, rel=1e-3)  # trapezoids of 0.01 s
    assert p.break_time_s == pytest.approx(BREAK_T, abs=0.011)


def test_force_at_the_frames_alone_misses_the_curve_at_one_frame_a_second(at_rates):
    # What the properties would be from the force at each frame's time: the defect above.
    log, rigs = at_rates
    rig = rigs[1.0]
    force = force_at(rig.time_s, DT, log)
    frames_only = tensile_properties(force, rig.analysis.strain.mean_y, WIDTH, None, CLAMP)
    good = rigs[1.0].tensile
    # Measured at 1 frame/s: TEA -2.7 %, stretch at break -1.6 %, F_max -0.6 %.
    assert frames_only.tea_j_m2 < 0.98 * good.tea_j_m2
    assert frames_only.stretch_at_break_pct < 0.99 * good.stretch_at_break_pct
    assert frames_only.max_force_n < 0.995 * good.max_force_n


def test_a_shift_the_motion_cannot_fix_gives_no_force():
    # Camera and machine both see one constant speed: any shift matches as well as another.
    rng = np.random.default_rng(5)
    t = np.arange(30) * 1.0
    mt = np.arange(-20.0, 80.0, 0.01)
    log = MachineLog(time_s=mt, force_n=900.0 * 0.01 * (mt + 20), crosshead_mm=0.01 * (mt + 20))
    eps = 0.01 * (t + DT + 20) / CLAMP
    jaw = 0.01 * (t + DT + 20) + rng.normal(0.0, 0.002, t.shape)
    rig = RigResult(uniform_analysis(eps - eps[0]), jaw_mm=jaw, time_s=t, time_source="interval")
    found = with_machine_log(rig, log, width_mm=WIDTH)
    assert not found.sync.determined and "one speed" in found.sync.problem
    assert found.force_n is None and found.crosshead_mm is None and found.tensile is None
    assert "--time-shift" in found.tensile_error
    # The same with a jaw that does not move (one region given for both plates).
    still = with_machine_log(replace(rig, jaw_mm=rng.normal(0.0, 0.002, t.shape)), log,
                             width_mm=WIDTH)  # fmt: skip
    assert not still.sync.determined and "--moving-plate" in still.sync.problem
    assert still.force_n is None and still.tensile is None
    # Given, the shift gives forces again.
    given = with_machine_log(rig, log, time_shift_s=DT, width_mm=WIDTH)
    np.testing.assert_allclose(given.force_n, 900.0 * 0.01 * (t + DT + 20), rtol=1e-9)


def test_the_real_zwick_film_log_gives_the_same_properties_at_any_frame_rate(shared_data):
    # The real testXpert film export (0.07 to 0.33 s between samples, break at 386 s), seen
    # by a camera whose optical strain is 97 % of the crosshead's less a 0.1 % seating.
    path = shared_data / "testing_machine" / "zwick_mts_instron"
    log = read_machine_log(path / "example_zwick_testxpert_film.csv")
    clamp = log.metadata["clamp_length_mm"]
    found = {}
    for fps in (0.5, 1.0, 10.0):
        t = np.arange(-3.0, 392.0, 1 / fps)
        e = 0.97 * np.interp(t + DT, log.time_s, log.crosshead_mm) / clamp
        e = e - 0.001 * (1 - np.exp(-e / 0.01))
        found[fps] = log_tensile_properties(
            t, e - e[0], DT, log.time_s, log.force_n, 11.4, None, clamp,
            crosshead_mm=log.crosshead_mm,
        )  # fmt: skip
    ref = found[10.0]
    assert ref.max_force_n == pytest.approx(log.force_n.max())  # the log's own peak: 86.5 N
    for p in found.values():
        for key in KEYS:
            assert getattr(p, key) == pytest.approx(getattr(ref, key), rel=5e-3), key
