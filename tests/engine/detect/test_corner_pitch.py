"""RES from the four corner clicks, the check on the spectral estimate."""

import numpy as np
import pytest

from napari_paperstrain.engine import Parameters, setup_first_frame, synth
from napari_paperstrain.engine.detect import (
    estimate_pitch,
    grid_contrast,
    pitch_from_corners,
    resolution_from_roi,
    roi_mask,
)
from napari_paperstrain.engine.grid import order_corners
from napari_paperstrain.engine.strain import scale_from_grid

# Tiny faint dots on textured paper with noise: the spectral lattice is the texture's.
TINY = synth.PaperSpec(
    shape=(415, 294), res_px_per_mm=32.7, dot_mm=0.114, n_rows=9, n_cols=6, blur_px=0.66,
    dot_contrast=0.40, texture=0.020, n_fibres=5, falloff=0.02, noise_sigma=0.0084, seed=226214,
)  # fmt: skip
# Large dots (over half the pitch): a naive edge count takes half or a third of the dots.
LARGE = synth.PaperSpec(
    shape=(578, 473), res_px_per_mm=36.39, dot_mm=0.528, n_rows=12, n_cols=10, blur_px=1.35,
    dot_contrast=0.38, texture=0.015, falloff=0.19, noise_sigma=0.0036, seed=876537,
)  # fmt: skip
SMALL_FIBROUS = synth.PaperSpec(
    shape=(233, 220), res_px_per_mm=16.94, dot_mm=0.158, n_rows=10, n_cols=10, blur_px=1.31,
    dot_contrast=0.57, texture=0.023, n_fibres=6, noise_sigma=0.004, seed=465933,
)  # fmt: skip


def _clicked(spec: synth.PaperSpec, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame 0 and corner clicks up to 0.17 pitch off in each axis (0.24 pitch away)."""
    seq = synth.make_sequence(spec, [synth.Motion()])
    rng = np.random.default_rng(seed)
    clicks = seq.corners + rng.uniform(-0.17, 0.17, (4, 2)) * spec.pitch_px
    return seq.frames[0], order_corners(clicks)


@pytest.mark.parametrize("spec", [TINY, LARGE, SMALL_FIBROUS], ids=["tiny", "large", "fibrous"])
@pytest.mark.parametrize("seed", [0, 1])
def test_corners_give_the_grid_shape_and_pitch(spec, seed):
    image, corners = _clicked(spec, seed)
    pitch, shape = pitch_from_corners(image, corners)
    assert shape == (spec.n_rows, spec.n_cols)
    # Clicks up to 0.24 pitch off the corner dots, over edges of 5 to 11 pitches.
    assert pitch == pytest.approx(spec.pitch_px, rel=0.03)


def test_the_corners_overrule_a_spectral_lattice_that_is_not_the_grid():
    image, corners = _clicked(TINY, 0)
    # The ROI with the margin setup_first_frame gives it (about 11 px here).
    mask = roi_mask(image.shape, corners, margin=11.0)
    spectral = estimate_pitch(image, mask)[0]
    assert abs(spectral / TINY.pitch_px - 1) > 0.1  # what the check is for
    # From four clicked dots, 0.24 pitch off at most: a seed for the dot filter, good to
    # a few per cent; the analysis then measures RES on the whole assigned grid.
    assert resolution_from_roi(image, corners, 1.0, mask) == pytest.approx(32.7, rel=0.02)
    first = setup_first_frame(image, corners, Parameters())
    assert first.assignment.valid.shape == (TINY.n_rows, TINY.n_cols)
    positions = first.assignment.positions[first.assignment.valid]
    assert len(positions) >= 0.9 * TINY.n_rows * TINY.n_cols
    assert scale_from_grid(first.assignment.positions, 1.0) == pytest.approx(32.7, rel=2e-3)


def test_agreeing_estimates_keep_the_spectral_precision():
    image, corners = _clicked(LARGE, 0)
    # The spectral pitch averages the whole ROI: 0.1 %, where the clicks give 3 %.
    assert resolution_from_roi(image, corners, 1.0) == pytest.approx(36.39, rel=1e-3)


def test_grid_contrast_prefers_the_true_grid_to_its_fractions_and_multiples():
    image, corners = _clicked(LARGE, 1)
    rows, cols = LARGE.n_rows, LARGE.n_cols
    true = grid_contrast(image, corners, (rows, cols))
    for other in [(rows, (cols - 1) // 3 + 1), (2 * rows - 1, cols), (rows + 1, cols + 1)]:
        assert grid_contrast(image, corners, other) < true
