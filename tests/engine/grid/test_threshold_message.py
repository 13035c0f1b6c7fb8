"""A threshold so high that most dots are lost is named, not a corner."""

import numpy as np
import pytest

from napari_paperstrain.engine import Parameters, setup_first_frame
from napari_paperstrain.engine.synth import demo_sequence


@pytest.fixture(scope="module")
def frame0():
    seq = demo_sequence(n_frames=2)
    return seq.frames[0], seq.corners


@pytest.mark.parametrize("factor", [2.5, 3.0])
def test_too_high_a_threshold_says_so(frame0, factor):
    image, corners = frame0
    auto = setup_first_frame(image, corners).threshold
    # Measured on the demo: 123 (2.5x) and 2 (3x) of its 180 dots are left.
    with pytest.raises(
        ValueError,
        match=r"^only \d+ dots were found in the ROI, where its "
        r"corners span about 180: the threshold is too high; lower "
        r"--threshold$",
    ):
        setup_first_frame(image, corners, Parameters(threshold=factor * auto))


def test_a_corner_off_its_dot_is_still_named(frame0):
    image, corners = frame0
    moved = np.array(corners, float)
    moved[0] += 11.0  # half a pitch, diagonally: between four dots
    with pytest.raises(ValueError, match=r"^ROI top-left corner .* is not on a dot"):
        setup_first_frame(image, moved)
