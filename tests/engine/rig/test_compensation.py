"""Camera-motion compensation with the fixed plate, and the moving jaw's travel.

A generated tensile test (1 % strain, Poisson's ratio 0.3) between a fixed and a moving
plate, photographed by a camera that drifts 2.9 px and turns 0.8 degrees over five frames.
The strains, from the lengths of the bases, do not see the camera's turn or drift (eq. 8's
image-axis parts would see the turn as ``cos(angle) - 1``, about -100 microstrain here);
the displacements and the jaw slip do, so compensation must remove it from them.
Frames are noise-free: with sensor noise the tracker's own error on so small a grid would
exceed the 20 microstrain tolerance and hide what is tested.
"""

from __future__ import annotations

import numpy as np
import pytest

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.engine import Parameters, RigError, analyze
from napari_paperstrain.engine.rig import camera_drift, compensate_analysis, run_rig

STRAIN_TOL = 20e-6  # the requirement; measured 2 microstrain


@pytest.fixture(scope="module")
def seq():
    return sp.rig_sequence(np.linspace(0.0, 0.01, 5))


@pytest.fixture(scope="module")
def raw(seq):
    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    return analyze(seq.frames, seq.corners, params)


def _errors(analysis, seq) -> tuple[float, float]:
    ey = np.abs(analysis.strain.mean_y - seq.true_strain_y).max()
    ex = np.abs(analysis.strain.mean_x - seq.true_strain_x).max()
    return float(ey), float(ex)


@pytest.mark.parametrize("motion", ["rigid", "similarity"])
def test_compensated_strains_are_true_and_uncompensated_are_not(seq, raw, motion):
    rig = run_rig(
        seq.frames,
        raw,
        fixed_region=seq.fixed_region,
        pattern=(3, 7),
        motion=motion,
    )
    ey, ex = _errors(rig.analysis, seq)
    assert ey < STRAIN_TOL and ex < STRAIN_TOL
    raw_ey, raw_ex = _errors(raw, seq)
    assert raw_ey < STRAIN_TOL and raw_ex < STRAIN_TOL  # a turn leaves the lengths alone
    # The bottom row sits half a pitch above the fixed clamp: the paper below it stretching
    # lifts it by 0.01 x 0.5 mm (image rows grow downwards), while the camera drift moves
    # it 2.9 px = 0.16 mm in the image.
    true_slip = -seq.true_strain_y * 0.5 * seq.spec.pitch_mm
    assert np.abs(rig.analysis.slip_mm - true_slip).max() < 1e-4  # measured 2.6e-5
    assert np.abs(raw.slip_mm - true_slip).max() > 0.05


def test_camera_drift_and_jaw_travel_are_recovered(seq, raw):
    rig = run_rig(
        seq.frames,
        raw,
        fixed_region=seq.fixed_region,
        moving_region=seq.moving_region,
        pattern=(3, 7),
    )
    assert rig.fixed.valid.all() and rig.moving.valid.all()
    assert np.abs(rig.fixed.corners - seq.fixed_corners).max() < 0.003
    centre = seq.corners.mean(axis=0)
    truth = camera_drift(seq.camera, centre)
    found = camera_drift(rig.camera, centre)
    np.testing.assert_allclose(found[:, :2], truth[:, :2], atol=0.003)  # px
    # Degrees: 0.0007 px corner errors over the 84 px board give ~1e-5 rad; measured 0.001.
    np.testing.assert_allclose(found[:, 2], truth[:, 2], atol=0.003)
    # The jaw moves 0.07 mm; the camera's 2.9 px drift (0.16 mm) is removed from it.
    np.testing.assert_allclose(rig.jaw_mm, seq.jaw_mm, atol=2e-4)


def test_still_camera_compensation_changes_nothing():
    seq = sp.rig_sequence(np.linspace(0.0, 0.01, 3), camera_shift_px=(0, 0), camera_rotation_deg=0)
    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    raw = analyze(seq.frames, seq.corners, params)
    rig = run_rig(seq.frames, raw, fixed_region=seq.fixed_region, pattern=(3, 7))
    # The plate's motion estimate adds no noise of its own worth speaking of.
    np.testing.assert_allclose(rig.analysis.strain.mean_y, raw.strain.mean_y, atol=2e-6)
    np.testing.assert_allclose(rig.analysis.strain.mean_x, raw.strain.mean_x, atol=2e-6)


def test_a_frame_without_the_fixed_plate_has_no_valid_marker(raw):
    lost = [np.eye(3)] * raw.n_frames
    lost[2] = np.full((3, 3), np.nan)
    out = compensate_analysis(raw, lost)
    assert not out.valid[2].any() and out.valid[1].sum() == raw.valid[1].sum()
    # Flags, gaps and the break are the tracker's, about the markers: they carry over.
    assert raw.tracking is not None and out.tracking is raw.tracking
    with pytest.raises(RigError, match="2 camera motions for 5 frames"):
        compensate_analysis(raw, lost[:2])


def test_a_log_without_moving_plate_or_shift_is_refused(seq, raw):
    from napari_paperstrain.engine.io import MachineLog

    t = np.arange(10.0)
    log = MachineLog(t, t, t)
    with pytest.raises(RigError, match="needs the moving plate"):
        run_rig(seq.frames, raw, log=log, times=np.arange(5.0))
    with pytest.raises(RigError, match="one image time per frame"):
        run_rig(seq.frames, raw, log=log, time_shift_s=0.0)


class _CountingFrames(list):
    """Frames that count how often each is read (as decodes of a lazy sequence)."""

    def __init__(self, frames):
        super().__init__(frames)
        self.reads = np.zeros(len(frames), int)

    def __getitem__(self, i):
        self.reads[i] += 1
        return super().__getitem__(i)


def test_plates_followed_during_the_analysis_read_each_frame_once(seq, raw):
    from napari_paperstrain.engine import iter_analyze
    from napari_paperstrain.engine.rig import PlateTracker

    frames = _CountingFrames(seq.frames)
    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    plates = PlateTracker([seq.fixed_region, seq.moving_region], (3, 7), len(frames))
    gen = iter_analyze(frames, seq.corners, params, on_frame=plates.step)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            analysis = stop.value
            break
    regions = dict(fixed_region=seq.fixed_region, moving_region=seq.moving_region)
    one_pass = run_rig(frames, analysis, pattern=(3, 7), tracks=plates.tracks(), **regions)
    np.testing.assert_array_equal(frames.reads, 1)
    two_pass = run_rig(seq.frames, raw, pattern=(3, 7), **regions)
    # The same frames, corners and motions: the results agree to the last bit.
    np.testing.assert_array_equal(one_pass.fixed.corners, two_pass.fixed.corners)
    np.testing.assert_array_equal(one_pass.jaw_mm, two_pass.jaw_mm)
    np.testing.assert_array_equal(one_pass.analysis.strain.mean_y, two_pass.analysis.strain.mean_y)
    with pytest.raises(RigError, match="1 plate tracks given for 2 plate regions"):
        run_rig(frames, analysis, pattern=(3, 7), tracks=plates.tracks()[:1], **regions)
    with pytest.raises(ValueError, match="plates fed frame 2, expected 0"):
        PlateTracker([seq.fixed_region], (3, 7), 5).step(2, seq.frames[2])
