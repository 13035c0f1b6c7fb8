"""Real photographs of a printed dot grid: the OpenCV 7x7 circle grid, hand-held."""

import re
from pathlib import Path

import numpy as np
import pytest

from napari_paperstrain.engine.frames import read_frame
from napari_paperstrain.engine.params import Parameters
from napari_paperstrain.engine.pipeline import setup_first_frame

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
GRIDS = DATA / "dot_grids" / "circles_7x7_webcam"
pytestmark = pytest.mark.skipif(
    not GRIDS.is_dir(), reason=f"real test data not found at {GRIDS} (only in the dev tree)"
)


def _opencv_centres(path: Path) -> np.ndarray:
    """The 49 centres of an OpenCV .dat file as (7, 7, 2) (row, col)."""
    text = path.read_text()
    numbers = [float(v) for v in re.findall(r"[-+]?\d+\.\d+e[-+]\d+", text.split("data:")[1])]
    xy = np.array(numbers).reshape(7, 7, 2)
    return xy[..., ::-1]


@pytest.mark.parametrize("index", [1, 5, 13])
def test_four_corner_dots_yield_all_49_dots(index):
    image = read_frame(GRIDS / f"circles{index}.png")
    ref = _opencv_centres(GRIDS / f"circles_corners{index}.dat")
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
    assert d.max() < 0.5
    assert np.median(d) <= 0.15
