"""The lens calibrated on a separate photograph of a chessboard (or of a dot grid).

A chessboard is rendered through the same 1 % barrel lens as test_camera.py's sequences;
the real photographs are OpenCV's 9 x 6 boards (one 640 x 480 stereo pair), the lab's
11 x 7 boards and the webcam's dot grids.
"""

from pathlib import Path

import numpy as np
import pytest
from test_camera import TOLERANCE, _error, _params, _sequence
from test_geometry import CAMERAS, SPEC, webcam_files

from napari_paperstrain.engine import PlateError, analyze
from napari_paperstrain.engine.geometry import (
    calibration_grid,
    estimate_distortion,
    fit_homography,
    grid_coverage,
    lens_from_image,
)
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.engine.synth import render_chessboard

CHESS = Path("chessboards")  # below the ``shared_data`` fixture's folder
K1 = CAMERAS["barrel"].k1  # 1 % barrel at the image corners


def test_lens_from_a_rendered_chessboard_corrects_the_barrel_sequence():
    rendered = render_chessboard(SPEC, CAMERAS["barrel"])  # 16 x 22 squares fill the view
    photo = rendered.image
    grid, kind = calibration_grid(photo)
    assert kind == "chessboard" and grid.shape[:2] == (15, 21)
    assert np.abs(grid - rendered.corners).max() < 0.005
    lens = lens_from_image(photo)
    assert lens.k1 == pytest.approx(K1, abs=2e-4)
    assert max(abs(lens.k2), abs(lens.p1), abs(lens.p2)) < 2e-4
    assert lens.residual_px < 0.02 and fit_homography(grid, 1.0, photo.shape).residual_px > 0.2
    assert grid_coverage(grid, photo.shape) > 0.5
    seq = _sequence("barrel", "stretch")
    k = tuple(lens.coefficients)
    corrected = analyze(
        seq.frames, seq.corners, _params(geometry="projective", lens_coefficients=k)
    )
    homography_only = analyze(seq.frames, seq.corners, _params(geometry="projective"))
    assert _error(corrected, seq) < TOLERANCE["stretch"], f"{_error(corrected, seq) * 1e6:.1f}"
    assert _error(homography_only, seq) > TOLERANCE["stretch"]


def test_target_kind_is_recognised_and_bad_requests_refused():
    photo = render_chessboard(SPEC, CAMERAS["barrel"]).image
    dots = _sequence("barrel", "rigid").frames[0]
    grid, kind = calibration_grid(dots)
    assert kind == "dots" and grid.shape[:2] == (12, 16)
    with pytest.raises(PlateError):
        calibration_grid(dots, "chessboard")
    with pytest.raises(ValueError, match="unknown calibration pattern"):
        calibration_grid(photo, "circles")
    with pytest.raises(ValueError, match="neither a chessboard nor a dot grid"):
        calibration_grid(np.full((120, 160), 0.8))
    assert grid_coverage(np.full((3, 3, 2), 5.0), (100, 100)) == 0.0


def _chess_files(shared_data: Path, *names: str) -> list[Path]:
    """The named chessboard photos; a missing one fails the test."""
    paths = [shared_data / CHESS / name for name in names]
    for path in paths:
        assert path.is_file(), f"{path} is missing from the shared data"
    return paths


def test_real_chessboard_lens_carries_over_to_the_other_photos(shared_data):
    names = ("left01.jpg", "left12.jpg", "right01.jpg")
    paths = _chess_files(shared_data, *(f"chess_9x6/{name}" for name in names))
    grids = {}
    for name, path in zip(names, paths, strict=True):
        image = read_frame(path)
        grid, kind = calibration_grid(image)
        assert kind == "chessboard" and sorted(grid.shape[:2]) == [6, 9], name
        grids[name] = grid
    shape = read_frame(paths[0]).shape
    lenses = {name: estimate_distortion(g, 1.0, shape) for name, g in grids.items()}
    # The same barrel from each photo alone (measured k1 -0.160, -0.151, -0.155 over
    # the half-diagonal): the two cameras of the pair have alike lenses.
    k1 = [lens.k1 for lens in lenses.values()]
    assert max(k1) < -0.1 and max(k1) - min(k1) < 0.02
    lens = lenses["left01.jpg"]
    # Measured 2026-12: left12 1.189 -> 0.264 px, right01 (the pair's other camera)
    # 0.711 -> 0.185 px.
    for name, (raw_min, bound) in {"left12.jpg": (1.0, 0.3), "right01.jpg": (0.6, 0.25)}.items():
        raw = fit_homography(grids[name], 1.0, shape).residual_px
        corrected = fit_homography(lens.undistort(grids[name]), 1.0, shape).residual_px
        assert raw > raw_min and corrected < bound, f"{name}: {raw:.3f} -> {corrected:.3f}"


def test_small_calibration_board_is_flagged_and_dot_grids_stay_dots(shared_data):
    (board,) = _chess_files(shared_data, "chess_11x7_lab/imgleft_image_00.tif")
    image = read_frame(board)
    grid, kind = calibration_grid(image)
    assert kind == "chessboard" and sorted(grid.shape[:2]) == [7, 11]
    assert grid_coverage(grid, image.shape) < 0.05  # the CLI warns below 0.1
    for index in (1, 5, 13):
        (photo,) = webcam_files(shared_data, f"circles{index}.png")
        grid, kind = calibration_grid(read_frame(photo))
        assert kind == "dots" and grid.shape[:2] == (7, 7), index
