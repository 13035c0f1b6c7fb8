"""The Tracker's fast path with markers missing: lost nodes are searched in windows.

A marker missing from the first frame (never tracked) or lost for good must not send
every later frame to the full search. These tests count the path each frame took
(:attr:`~napari_paperstrain.engine.track._tracker.TrackReport.paths`) and check that the fast
path gives the full search's positions, recovers a reappearing marker and still lets a
jump re-register the grid; and that the Tracker's windowed checks equal the whole-frame
ones. Nothing here is timed.
"""

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

import napari_paperstrain.engine.synth._events as synth_events
import napari_paperstrain.engine.track._tracker as tracker
from _tracking import params_of, track_frames
from napari_paperstrain.engine.track import (
    MarkerFlag,
    dot_asymmetry,
    few_newly_lost,
    local_texture_similarity,
    texture_similarity,
)

TOL_PX = 0.05
N_FRAMES = 12
MISSING = synth_events.Occlusion((2, 3), (0,), "speck")  # hidden in frame 0 only
LOST = synth_events.Occlusion((6, 10), tuple(range(4, N_FRAMES)), "speck")  # for good
BACK = synth_events.Occlusion((8, 5), (4, 5, 6), "speck")  # reappears in frame 7
JUMP_FRAME, JUMP_PX = 9, 2 * synth_events.EVENT_SPEC.pitch_px


def _track(frames, corners, seq):
    """Positions, validity and the closed report of ``frames`` tracked frame by frame."""
    positions, valid, _, report, _ = track_frames(frames, corners, params_of(seq))
    return positions, valid, report


@pytest.fixture(scope="module")
def missing():
    seq = synth_events.occlusion_sequence((MISSING, LOST, BACK), n_frames=N_FRAMES)
    return seq, _track(seq.frames, seq.corners, seq)


def _error(positions, valid, truth):
    err = np.hypot(*np.moveaxis((positions - positions[0]) - (truth - truth[0]), -1, 0))
    return np.where(valid & valid[0], err, np.nan)


def test_missing_and_lost_markers_keep_the_fast_path(missing):
    _, (_, valid, report) = missing
    assert not valid[0][MISSING.node] and not valid[:, *MISSING.node].any()
    # Frame 4 hides two seen markers, a local loss (few_newly_lost): they are searched in
    # windows from that frame on, while one stays lost for good; no full search at all.
    expected = ["first", "fast", "fast", "fast"] + ["windows"] * (N_FRAMES - 4)
    assert report.paths == expected
    assert report.reregistered == [] and report.break_frame is None


def test_windowed_search_recovers_a_reappearing_marker(missing):
    seq, (pos, valid, report) = missing
    r, c = BACK.node
    assert not valid[4:7, r, c].any() and valid[7:, r, c].all()
    assert (r, c, 4, 7) in report.gaps
    assert report.flags[7, r, c] & MarkerFlag.RECOVERED
    assert not valid[4:, *LOST.node].any()
    assert (*LOST.node, 4, None) in report.gaps
    others = valid[0].copy()
    others[LOST.node] = others[BACK.node] = False
    assert valid[:, others].all()
    assert np.nanmax(_error(pos, valid, seq.true_positions)) < TOL_PX


def test_fast_path_gives_the_full_search_positions(missing, monkeypatch):
    seq, (pos, valid, _) = missing
    monkeypatch.setattr(tracker, "fast_match", lambda *args, **kwargs: None)
    full_pos, full_valid, full_report = _track(seq.frames, seq.corners, seq)
    assert set(full_report.paths[1:]) == {"search"}
    np.testing.assert_array_equal(valid, full_valid)
    np.testing.assert_allclose(pos[valid], full_pos[valid], atol=1e-4)


def test_a_jump_still_reregisters_while_a_marker_is_lost(missing):
    seq, _ = missing
    # The camera bumped two pitches down at JUMP_FRAME (rolled: the paper wraps round,
    # the grid stays inside the frame).
    frames = [
        np.roll(f, int(JUMP_PX), axis=0) if i >= JUMP_FRAME else f
        for i, f in enumerate(seq.frames)
    ]
    truth = seq.true_positions.copy()
    truth[JUMP_FRAME:, ..., 0] += JUMP_PX
    pos, valid, report = _track(frames, seq.corners, seq)
    assert [f for f, _ in report.reregistered] == [JUMP_FRAME]
    assert report.paths[JUMP_FRAME] == "search"
    assert report.paths[JUMP_FRAME + 1 :] == ["windows"] * (N_FRAMES - JUMP_FRAME - 1)
    assert np.nanmax(_error(pos, valid, truth)) < TOL_PX


def _asymmetry_by_map_coordinates(image, centres, radius_px, depth):
    """The asymmetry's definition, evaluated with scipy on the whole image."""
    c = np.asarray(centres, float)
    out = np.full(len(c), np.nan)
    ok = np.isfinite(c).all(axis=1) & (depth > 0)
    reach = radius_px + 2.0
    k = int(np.ceil(reach))
    dy, dx = np.mgrid[-k : k + 1, -k : k + 1]
    half = ((dy > 0) | ((dy == 0) & (dx > 0))) & (dy * dy + dx * dx <= reach * reach)
    d = np.stack([dy[half], dx[half]], axis=1).astype(float)
    img = np.asarray(image, float)
    plus = (c[ok][:, None, :] + d[None]).reshape(-1, 2).T
    minus = (c[ok][:, None, :] - d[None]).reshape(-1, 2).T
    a = map_coordinates(img, plus, order=1, mode="nearest").reshape(ok.sum(), -1)
    b = map_coordinates(img, minus, order=1, mode="nearest").reshape(ok.sum(), -1)
    out[ok] = np.sqrt(np.mean((a - b) ** 2, axis=1)) / depth[ok]
    return out


def test_windowed_checks_equal_the_whole_frame_ones():
    rng = np.random.default_rng(3)
    image = rng.random((120, 160)).astype(np.float32)
    # Centres inside, at and beyond the border (the "nearest" mode), one NaN, one flat.
    centres = np.column_stack([rng.uniform(-4, 124, 300), rng.uniform(-4, 164, 300)])
    centres[5] = np.nan
    depth = rng.uniform(0.1, 1.0, 300)
    depth[7] = 0.0
    np.testing.assert_allclose(
        dot_asymmetry(image, centres, 4.3, depth),
        _asymmetry_by_map_coordinates(image, centres, 4.3, depth),
        rtol=1e-6,
    )
    points = np.column_stack([rng.integers(0, 120, 2000), rng.integers(0, 160, 2000)])
    values = rng.random(2000)
    for affine in (
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        [[1.01, 0.002, 3.3], [-0.001, 0.99, -7.7]],  # some points leave the frame
        [[1.0, 0.0, 119.0], [0.0, 1.0, 0.0]],  # most leave it; some land on the last row
    ):
        affine = np.array(affine)
        whole = texture_similarity(values, image, points, affine)
        np.testing.assert_allclose(
            local_texture_similarity(values, image, points, affine), whole, rtol=1e-9
        )


@pytest.mark.parametrize(
    ("n_failed", "n_seen", "shape", "local"),
    [
        (1, 4, (2, 2), True),  # one node alone never fails in a jump
        (2, 192, (12, 16), True),
        (5, 192, (12, 16), True),
        (6, 192, (12, 16), False),  # half the shorter side: could be an edge row
        (12, 192, (12, 16), False),  # a whole edge column, as after a jump
        (10, 100, (30, 30), False),  # over 5 % of the seen nodes
        (0, 192, (12, 16), False),
    ],
)
def test_few_newly_lost_separates_covered_dots_from_a_jump(n_failed, n_seen, shape, local):
    assert few_newly_lost(n_failed, n_seen, shape) is local


def test_a_covered_edge_row_sends_the_frame_to_the_full_search():
    """A whole edge column hidden at once looks like a jump: the full search decides."""
    spec = synth_events.EVENT_SPEC
    column = tuple(synth_events.Occlusion((r, 0), (6,), "speck") for r in range(spec.n_rows))
    seq = synth_events.occlusion_sequence(column, n_frames=8)
    pos, valid, report = _track(seq.frames, seq.corners, seq)
    assert report.paths[1:7] == ["fast"] * 5 + ["search"]
    assert not valid[6, :, 0].any() and valid[7].all()
    assert np.nanmax(_error(pos, valid, seq.true_positions)) < TOL_PX


@pytest.mark.parametrize("slip_pitches", [0.15, 0.3])
def test_a_local_slip_in_windows_equals_the_full_search(slip_pitches, monkeypatch):
    """Four dots sliding sideways (a local slip near a jaw) fail their predictions: the
    windows give the full search's verdicts and positions (tracked at 0.15 pitch, rejected
    by the motion gate at 0.3)."""
    from scipy.ndimage import shift

    spec = synth_events.EVENT_SPEC
    seq = synth_events.occlusion_sequence((), n_frames=8)
    frames = [f.copy() for f in seq.frames]
    for i in range(5, 8):
        c = seq.true_positions[i][10:12, 7:9].reshape(-1, 2)
        r0, c0 = np.floor(c.min(0) - spec.pitch_px / 2).astype(int)
        r1, c1 = np.ceil(c.max(0) + spec.pitch_px / 2).astype(int)
        block = frames[i][r0:r1, c0:c1].astype(float)
        moved = shift(block, (0, slip_pitches * spec.pitch_px), order=3, mode="nearest")
        frames[i][r0:r1, c0:c1] = moved
    pos, valid, report = _track(frames, seq.corners, seq)
    assert report.paths[5] == "windows"
    monkeypatch.setattr(tracker, "fast_match", lambda *args, **kwargs: None)
    full_pos, full_valid, _ = _track(frames, seq.corners, seq)
    np.testing.assert_array_equal(valid, full_valid)
    assert valid[5:, 10:12, 7:9].all() == (slip_pitches < 0.25)
    np.testing.assert_allclose(pos[valid], full_pos[valid], atol=1e-4)
