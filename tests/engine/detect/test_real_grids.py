"""Real photographs of a printed dot grid: the OpenCV 7x7 circle grid, hand-held."""

import re
from pathlib import Path

import numpy as np
import pytest

from napari_paperstrain.engine import Parameters, setup_first_frame
from napari_paperstrain.engine.io import read_frame

#: Below the ``shared_data`` fixture's folder (the tests skip only when it is absent).
GRIDS = Path("dot_grids") / "circles_7x7_webcam"


def _opencv_centres(path: Path) -> np.ndarray:
    """The 49 centres of an OpenCV .dat file as (7, 7, 2) (row, col)."""
    text = path.read_text()
    numbers = [float(v) for v in re.findall(r"[-+]?\d+\.\d+e[-+]\d+", text.split("data:")[1])]
    xy = np.array(numbers).reshape(7, 7, 2)
    return xy[..., ::-1]


# Bounds (px) on the max and median distance to OpenCV's centres, measured 2026-12
# (max / median): photo 1 0.067 / 0.026, 5 0.055 / 0.025, 13 0.257 / 0.091; about 3x on
# 1 and 5, and 13 keeps its original 0.5 / 0.15 (already within 2x of the measured).
BOUNDS = {1: (0.2, 0.08), 5: (0.2, 0.08), 13: (0.5, 0.15)}


@pytest.mark.parametrize("index", sorted(BOUNDS))
def test_four_corner_dots_yield_all_49_dots(shared_data, index):
    grids = shared_data / GRIDS
    photo, dat = grids / f"circles{index}.png", grids / f"circles_corners{index}.dat"
    for path in (photo, dat):
        assert path.is_file(), f"{path} is missing from the shared data"
    image = read_frame(photo)
    ref = _opencv_centres(dat)
    rng = np.random.default_rng(index)
    pitch = np.median(np.linalg.norm(np.diff(ref, axis=1), axis=-1))
    # Corners as a user clicks them: within a quarter pitch of the dot.
    corners = np.array([ref[0, 0], ref[0, -1], ref[-1, -1], ref[-1, 0]])
    corners += rng.uniform(-0.17, 0.17, (4, 2)) * pitch
    first = setup_first_frame(image, corners, Parameters(base_m=1))
    found = first.assignment.positions
    assert first.assignment.valid.shape == (7, 7) and first.assignment.valid.all()
    # OpenCV orders its grid its own way: compare each dot with the nearest reference.
    d = np.linalg.norm(found.reshape(-1, 1, 2) - ref.reshape(1, -1, 2), axis=-1).min(axis=1)
    max_px, median_px = BOUNDS[index]
    assert d.max() < max_px, f"{d.max():.3f} px"
    assert np.median(d) <= median_px, f"{np.median(d):.3f} px"
