"""Chessboard corners of the reference plates, on rendered plates and real photographs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.engine import PlateError
from napari_paperstrain.engine.detect import find_chessboard_corners
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.engine.rig import plate_motion, track_plate

CHESS = Path("chessboards")  # below the ``shared_data`` fixture's folder

# Rendered plates are exact (synth_plates): the error is the detector's own. Measured
# 0.0005 px mean, 0.0008 px max; 0.003 px leaves room for other BLAS and platforms.
SUBPIXEL_TOL_PX = 0.003


def _similarity(angle_deg: float, scale: float, centre, offset) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    m = np.eye(3)
    m[:2, :2] = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = np.asarray(centre, dtype=float)
    m[:2, 2] = c - m[:2, :2] @ c + np.asarray(offset, dtype=float)
    return m


@pytest.mark.parametrize("seed", range(4))
def test_corners_of_rendered_plates_are_subpixel_exact(seed):
    rng = np.random.default_rng(seed)
    spec = sp.PlateSpec(
        pattern=(5, 7),
        square_px=rng.uniform(12, 18),
        centre=(80 + rng.uniform(-1, 1), 100 + rng.uniform(-1, 1)),
        angle_deg=rng.uniform(-20, 20),
    )
    image = np.full((160, 200), 0.8)
    truth = sp.render_plate(image, spec)
    found = find_chessboard_corners(image, None, (5, 7))
    assert found.shape == (5, 7, 2)
    assert np.linalg.norm(found - truth, axis=-1).max() < SUBPIXEL_TOL_PX


def test_quarter_turned_board_is_reindexed_to_the_pattern():
    spec = sp.PlateSpec(pattern=(4, 6), square_px=14.0, centre=(100.2, 90.6), angle_deg=90.0)
    image = np.full((200, 180), 0.8)
    truth = sp.render_plate(image, spec)
    found = find_chessboard_corners(image, None, (6, 4))
    assert found.shape == (6, 4, 2)
    # Rows run downwards and columns rightwards, whichever way the board was printed.
    assert np.all(np.diff(found[..., 0], axis=0) > 0)
    assert np.all(np.diff(found[..., 1], axis=1) > 0)
    d, _ = cKDTree(truth.reshape(-1, 2)).query(found.reshape(-1, 2))
    assert d.max() < SUBPIXEL_TOL_PX


def test_region_selects_one_of_two_plates():
    image = np.full((300, 200), 0.8)
    top = sp.render_plate(image, sp.PlateSpec(pattern=(3, 5), centre=(60.0, 100.0)))
    sp.render_plate(image, sp.PlateSpec(pattern=(3, 5), centre=(230.0, 100.0)))
    found = find_chessboard_corners(image, (10, 30, 110, 170), (3, 5))
    assert np.linalg.norm(found - top, axis=-1).max() < SUBPIXEL_TOL_PX


def test_missing_or_incomplete_board_is_a_clear_error():
    image = np.full((160, 200), 0.8)
    with pytest.raises(PlateError, match="no 5x7 chessboard"):
        find_chessboard_corners(image, None, (5, 7))
    sp.render_plate(image, sp.PlateSpec(pattern=(5, 7), centre=(80.0, 100.0)))
    found = r"incomplete chessboard: (5x7|7x5) inner corners found, 6x7 expected"
    with pytest.raises(PlateError, match=found):
        find_chessboard_corners(image, None, (6, 7))
    with pytest.raises(PlateError, match="outside the image"):
        find_chessboard_corners(image, (500, 500, 600, 600))


def test_tracking_follows_drift_rotation_and_a_jump_of_a_whole_square():
    spec = sp.PlateSpec(pattern=(4, 6), square_px=14.0, centre=(90.3, 110.7), angle_deg=4.0)
    # A slow drift with rotation and zoom, then a jump by one square between frames 3 and 4:
    # a tracker that only looks near its prediction would label every corner one off.
    offsets = [(0, 0), (0.7, 1.1), (1.5, 2.0), (2.2, 3.1), (16.2, 3.1), (17.0, 4.0)]
    frames, truth = [], []
    for i, off in enumerate(offsets):
        m = _similarity(0.6 * i, 1 + 0.002 * i, spec.centre, off)
        image = np.full((200, 240), 0.7)
        truth.append(sp.render_plate(image, spec, m))
        frames.append(image)
    track = track_plate(frames, (40, 50, 150, 180), (4, 6))
    assert track.valid.all()
    assert not track.reacquired[:4].any() and track.reacquired[4]
    assert np.linalg.norm(track.corners - np.array(truth), axis=-1).max() < SUBPIXEL_TOL_PX
    # The fitted motion is the rendered one: it moves frame 0's true corners onto this
    # frame's within the corners' own accuracy.
    for true, fitted in zip(truth, track.motions(), strict=True):
        moved = fitted(truth[0].reshape(-1, 2)).reshape(true.shape)
        assert np.linalg.norm(moved - true, axis=-1).max() < SUBPIXEL_TOL_PX


def test_plate_motion_kinds_and_bad_kind():
    rng = np.random.default_rng(7)
    src = rng.uniform(0, 100, (12, 2))
    m = _similarity(1.5, 1.01, (50, 50), (3.0, -2.0))
    dst = src @ m[:2, :2].T + m[:2, 2]
    np.testing.assert_allclose(plate_motion(src, dst).params, m, atol=1e-12)
    rigid = plate_motion(src, dst, "rigid").params
    assert np.linalg.det(rigid[:2, :2]) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(ValueError, match="kind 'perspective' is unknown"):
        plate_motion(src, dst, "perspective")


def _chess_file(shared_data: Path, name: str) -> Path:
    """A real chessboard file; a missing one fails the test."""
    path = shared_data / CHESS / name
    assert path.is_file(), f"{path} is missing from the shared data"
    return path


def _opencv_corners(path: Path) -> np.ndarray:
    """(row, col) corners of an OpenCV corner file (x, y pairs in its data list)."""
    data = re.search(r"data:\s*\[(.*?)\]", path.read_text(), re.S).group(1)
    values = np.array([float(v) for v in data.replace("\n", " ").split(",")])
    return values.reshape(-1, 2)[:, ::-1]


@pytest.mark.parametrize(
    ("name", "pattern"),
    [("chess1", (7, 5)), ("chess4", (7, 5)), ("chess9", (21, 19))],
)
def test_real_boards_agree_with_opencv_reference_corners(shared_data, name, pattern):
    image = read_frame(_chess_file(shared_data, f"chess_refs/{name}.png"))
    found = find_chessboard_corners(image, None, pattern).reshape(-1, 2)
    ref = _opencv_corners(_chess_file(shared_data, f"chess_refs/chess_corners{name[5:]}.dat"))
    assert len(found) == len(ref) == pattern[0] * pattern[1]
    dist, nearest = cKDTree(found).query(ref)
    assert len(set(nearest.tolist())) == len(ref)  # one to one
    # OpenCV's own sub-pixel corners are the reference; measured max 0.13 to 0.28 px.
    assert dist.max() < 0.5


@pytest.mark.parametrize(
    ("name", "pattern"),
    [
        ("chess_9x6/left01.jpg", (6, 9)),
        ("chess_9x6/left12.jpg", (6, 9)),
        ("chess_9x6/right01.jpg", (6, 9)),
        ("chess_11x7_lab/imgleft_image_00.tif", (7, 11)),
        ("chess_11x7_lab/imgleft_image_14.tif", (7, 11)),
        ("chess_11x7_lab/imgright_image_07.tif", (7, 11)),
    ],
)
def test_all_inner_corners_of_real_boards_are_found(shared_data, name, pattern):
    found = find_chessboard_corners(read_frame(_chess_file(shared_data, name)), None, pattern)
    assert found.shape == (*pattern, 2) and np.isfinite(found).all()
    # A lattice of neighbours: every step along a row is similar to the mean step, so no
    # corner is a stray saddle (perspective changes steps by well under a half).
    steps = np.linalg.norm(np.diff(found, axis=1), axis=-1)
    assert np.all(np.abs(steps / steps.mean() - 1) < 0.5)
