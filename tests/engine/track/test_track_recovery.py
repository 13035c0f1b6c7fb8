"""Tracking that survives real tests: occlusions, fibres, jumps of several pitches, a tear.

Every sequence is generated (:mod:`napari_paperstrain.engine.synth._events`) with exactly
known dot centres, noise 0.004 and paper texture 0.02. Displacement errors are against
that truth; on these frames every clean marker stays within 0.04 px (measured max
0.034 px), so the tolerance for a recovered marker is the same 0.05 px as for the rest.
"""

from dataclasses import replace

import numpy as np
import pytest

import napari_paperstrain.engine.synth._events as synth_events
from _tracking import params_of, track_frames
from napari_paperstrain.engine import Tracks, analyze, measure, synth
from napari_paperstrain.engine.detect import refine_subpixel
from napari_paperstrain.engine.io import summary
from napari_paperstrain.engine.track import MarkerFlag, find_break, register_pattern

PITCH = synth_events.EVENT_SPEC.pitch_px
TOL_PX = 0.05


def _track(seq):
    """Positions (F, R, C, 2), validity, strength, the closed report and the first frame."""
    return track_frames(seq.frames, seq.corners, params_of(seq))


def _displacement_error(positions, valid, truth):
    """|measured - true| displacement from frame 0, px, NaN where invalid."""
    err = np.hypot(*np.moveaxis((positions - positions[0]) - (truth - truth[0]), -1, 0))
    return np.where(valid & valid[0], err, np.nan)


def _has(flags, flag):
    return (flags & int(flag)) != 0


# ---------------------------------------------------------------- occlusions and fibres

SPECK = synth_events.Occlusion((3, 4), (4, 5, 6), "speck")
CORNER = synth_events.Occlusion((0, 0), (2, 3), "speck")
FIBRE = synth_events.Occlusion((7, 9), (3, 4, 5, 6, 7), "fibre")


@pytest.fixture(scope="module")
def occluded():
    seq = synth_events.occlusion_sequence((SPECK, CORNER, FIBRE))
    return seq, _track(seq)


def test_hidden_marker_is_recovered_when_it_reappears(occluded):
    seq, (pos, valid, _, report, _) = occluded
    err = _displacement_error(pos, valid, seq.true_positions)
    for occ, back in ((SPECK, 7), (CORNER, 4)):
        r, c = occ.node
        assert not valid[list(occ.frames), r, c].any()
        assert _has(report.flags[list(occ.frames), r, c], MarkerFlag.NOT_FOUND).all()
        # Found again on its own dot, flagged, and the gap recorded.
        assert valid[back:, r, c].all()
        assert _has(report.flags[back, r, c], MarkerFlag.RECOVERED)
        assert (r, c, occ.frames[0], back) in report.gaps
        assert np.nanmax(err[back:, r, c]) < TOL_PX


def test_fibre_across_a_dot_is_flagged_not_trusted(occluded):
    seq, (_, valid, _, report, first) = occluded
    r, c = FIBRE.node
    frames = list(FIBRE.frames)
    assert _has(report.flags[frames, r, c], MarkerFlag.ASYMMETRIC).all()
    assert not valid[frames, r, c].any()
    assert valid[frames[-1] + 1 :, r, c].all()
    # Trusted, its centre would be off by far more than the tracking error.
    radius = 0.5 * first.dot_mm * first.res_px_per_mm
    frame = frames[1]
    biased, ok, _ = refine_subpixel(
        seq.frames[frame], seq.true_positions[frame, r, c][None], radius, PITCH
    )
    assert ok[0]
    assert np.hypot(*(biased[0] - seq.true_positions[frame, r, c])) > 0.15


def test_occlusions_flag_nothing_else(occluded):
    seq, (pos, valid, _, report, _) = occluded
    touched = np.zeros(valid.shape[1:], bool)
    for occ in (SPECK, CORNER, FIBRE):
        touched[occ.node] = True
    assert valid[:, ~touched].all()
    assert (report.flags[:, ~touched] == 0).all()
    assert report.reregistered == [] and report.break_frame is None
    assert np.nanmax(_displacement_error(pos, valid, seq.true_positions)) < TOL_PX


# ---------------------------------------------------------------- jumps


@pytest.mark.parametrize(
    ("jump", "margin"),
    [
        ((3 * PITCH, 0.0), 0),  # the printed grid ends at the ROI
        ((3 * PITCH, 0.0), 2),  # 2 more printed rows and columns all round: dots are ambiguous
        ((-2 * PITCH, 3 * PITCH), 2),
        ((3.3 * PITCH, -0.4 * PITCH), 0),  # off the lattice
    ],
)
def test_jump_of_several_pitches_is_reregistered(jump, margin):
    seq = synth_events.jump_sequence(jump, jump_frame=5, roi_margin=margin)
    pos, valid, _, report, _ = _track(seq)
    truth = seq.true_positions
    if margin:
        truth = truth[:, margin:-margin, margin:-margin]
    assert [f for f, _ in report.reregistered] == [5]
    np.testing.assert_allclose(report.reregistered[0][1], jump, atol=0.5)
    assert _has(report.flags[5], MarkerFlag.REREGISTERED).all()
    assert not _has(report.flags, MarkerFlag.AMBIGUOUS).any()
    err = _displacement_error(pos, valid, truth)
    assert np.nanmax(err) < TOL_PX
    # Every marker still in view is tracked; those that left it are flagged, not moved.
    inside = (truth[..., 0] > 10) & (truth[..., 0] < seq.spec.shape[0] - 10)
    assert (valid == inside).all()
    assert _has(report.flags[~inside], MarkerFlag.NOT_FOUND).all()


def test_dots_alone_cannot_tell_whole_pitch_jumps_apart():
    # Why the texture is needed: on a grid printed beyond the ROI, the predicted pattern
    # fits the new maxima equally at every lattice shift.
    g = synth.grid_centres(replace(synth_events.EVENT_SPEC, n_rows=14, n_cols=18))
    nodes = g[2:-2, 2:-2].reshape(-1, 2)
    maxima = g.reshape(-1, 2) + np.array([PITCH, 0.0])
    reg = register_pattern(nodes, maxima, PITCH, 4 * PITCH)
    assert reg.ambiguous and reg.matched == len(nodes)

    def texture(affine):  # only the true motion (a pure one-pitch shift) matches the paper
        return 1.0 if np.allclose(affine, [[1, 0, PITCH], [0, 1, 0]], atol=1e-3) else 0.0

    told = register_pattern(nodes, maxima, PITCH, 4 * PITCH, texture)
    assert not told.ambiguous
    np.testing.assert_allclose(told.shift, (PITCH, 0.0), atol=1e-6)


def test_frame_by_frame_tracking_of_the_pipeline_survives_the_jump():
    # track.track_frame (the pipeline's step) re-registers too, from the dots alone.
    seq = synth_events.jump_sequence((3 * PITCH, 0.0))
    a = analyze(seq.frames, seq.corners, params_of(seq))
    assert a.valid.all()
    assert np.nanmax(_displacement_error(a.positions, a.valid, seq.true_positions)) < TOL_PX


def test_skipped_frames_of_a_tensile_test_are_reregistered():
    # The top row moves 0.78 pitch, the bottom row not at all: no single shift fits,
    # and nearest matching would give the top half its neighbours' dots.
    seq = synth_events.skipped_sequence()
    pos, valid, _, report, _ = _track(seq)
    assert [f for f, _ in report.reregistered] == [5]
    assert valid.all()
    assert np.nanmax(_displacement_error(pos, valid, seq.true_positions)) < TOL_PX
    a = analyze(seq.frames, seq.corners, params_of(seq))
    assert a.valid.all()
    np.testing.assert_allclose(a.strain.mean_y, seq.true_strain_y, atol=30e-6)


# ---------------------------------------------------------------- tear


@pytest.fixture(scope="module")
def torn():
    seq = synth_events.tear_sequence(tear_frame=6, gap_px=9.0)
    return seq, _track(seq)


def test_tear_ends_tracking_at_the_last_valid_frame(torn):
    seq, (pos, valid, _, report, _) = torn
    assert report.break_frame == 6 and report.last_valid_frame == 5
    assert valid[:6].all() and not valid[6:].any()
    assert np.isnan(pos[6:]).all()
    assert _has(report.flags[6:], MarkerFlag.BROKEN).all()
    assert np.nanmax(_displacement_error(pos[:6], valid[:6], seq.true_positions[:6])) < TOL_PX


def test_slowly_opening_crack_is_a_break_once_a_quarter_pitch_wide():
    # 3 px more per frame (0.14 pitch): both halves are tracked while the crack is
    # narrower than a quarter pitch (5.5 px), then tracking ends.
    seq = synth_events.tear_sequence(tear_frame=6, gap_px=3.0)
    pos, valid, _, report, _ = _track(seq)
    assert report.break_frame == 7
    assert valid[6].all()
    assert np.nanmax(_displacement_error(pos[:7], valid[:7], seq.true_positions[:7])) < TOL_PX


def test_summary_reports_the_break(torn):
    seq, (pos, valid, strength, report, first) = torn
    a = measure(Tracks(first, params_of(seq), pos, valid, strength, report=report))
    names = [""] * len(seq.frames)
    s = summary(a, names)
    assert s["break_frame"] == 6 and s["last_valid_frame"] == 5
    assert np.isnan(a.strain.mean_y[6:]).all()
    np.testing.assert_allclose(a.strain.mean_y[:6], seq.true_strain_y[:6], atol=1e-4)
    # The tracker's own report, where the analysis carries it, says the same about the
    # break (it also knows the re-registrations, which the positions alone do not show).
    a.tracking = report
    with_report = summary(a, names)
    for key in ("break_frame", "last_valid_frame"):
        assert with_report[key] == s[key], key
    # Frame-by-frame tracking (the pipeline's) goes on past the break: the summary
    # finds the crack in the positions.
    b = analyze(seq.frames, seq.corners, params_of(seq))
    assert summary(b, names)["break_frame"] == 6


def test_scattered_losses_and_edge_losses_are_not_a_break():
    g = synth.grid_centres(synth_events.EVENT_SPEC)
    valid = np.ones(g.shape[:2], bool)
    stretched = (g - g.mean(axis=(0, 1))) * [1.01, 0.9975] + g.mean(axis=(0, 1))
    for seed in range(50):
        # 5 % of the markers hidden at random (dust, fibres) is no crack.
        lost = np.random.default_rng(seed).random(valid.shape) < 0.05
        assert not find_break(g, valid, stretched, ~lost, valid, PITCH)
    edge = valid.copy()
    edge[-2:] = False  # two rows leave the view
    assert not find_break(g, valid, g + 30.0, edge, valid, PITCH)
    row = valid.copy()
    row[5] = False  # a whole row vanishing between visible rows is a crack
    assert find_break(g, valid, stretched, row, valid, PITCH)
    torn_grid = stretched.copy()
    torn_grid[:5, :, 0] -= 0.3 * PITCH
    assert find_break(g, valid, torn_grid, valid, valid, PITCH)


def test_clean_sequence_tracks_as_the_pipeline():
    seq = synth.demo_sequence(n_frames=8)
    pos, valid, _, report, _ = _track(seq)
    a = analyze(seq.frames, seq.corners, params_of(seq))
    assert valid.all() and (report.flags == 0).all() and report.gaps == []
    np.testing.assert_allclose(pos, a.positions, atol=1e-9)
