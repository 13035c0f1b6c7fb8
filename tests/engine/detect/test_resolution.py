"""Tests of grid pitch, RES and dot-size estimation (engine/resolution.py).

Synthetic grids are rendered here with known pitch, angle and dot size; the real webcam
photos of a printed 7 x 7 circle grid are checked against OpenCV's detected centres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage as ndi
from scipy.spatial import ConvexHull, cKDTree
from scipy.special import erfc
from skimage.draw import polygon

from napari_paperstrain.engine.detect import (
    estimate_dot_diameter,
    estimate_pitch,
    estimate_resolution,
)

#: Below the ``shared_data`` fixture's folder (the tests skip only when it is absent).
WEBCAM = Path("dot_grids") / "circles_7x7_webcam"
NO_GRID = "no periodic dot grid found"


def grid_image(
    shape: tuple[int, int],
    pitch: float,
    angle_deg: float = 0.0,
    dot_frac: float = 0.3,
    *,
    edge: float = 0.6,
    noise: float = 0.01,
    texture: float = 0.0,
    falloff: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """Dark soft-edged discs on bright paper at the nodes of a rotated square lattice.

    The grid's row direction is (sin a, cos a) in (row, col), the convention of
    ``estimate_pitch``.  ``edge`` is the Gaussian sigma (px) of the disc edge, ``texture``
    the relative amplitude of blurred paper texture, ``falloff`` the relative vignetting
    at the corners.
    """
    rng = np.random.default_rng(seed)
    M, N = shape
    t = np.radians(angle_deg)
    rows = np.arange(M)[:, None] - 0.3 * pitch  # the lattice origin off the pixel grid
    cols = np.arange(N)[None, :] - 0.6 * pitch
    u = (rows * np.sin(t) + cols * np.cos(t)) / pitch
    v = (rows * np.cos(t) - cols * np.sin(t)) / pitch
    dist = pitch * np.hypot(u - np.rint(u), v - np.rint(v))
    dots = 0.5 * erfc((dist - 0.5 * dot_frac * pitch) / (np.sqrt(2) * edge))
    radius2 = ((np.arange(M)[:, None] - M / 2) / M) ** 2 + ((np.arange(N)[None] - N / 2) / N) ** 2
    paper = 0.85 * (1 - falloff * radius2 / 0.5)
    if texture:
        grain = ndi.gaussian_filter(rng.standard_normal(shape), 2.0)
        paper = paper * (1 + texture * grain / grain.std())
    img = paper * (1 - 0.7 * dots) + noise * rng.standard_normal(shape)
    return np.clip(img, 0, 1).astype(np.float32)


def size_for(pitch: float, cells: float = 10) -> tuple[int, int]:
    side = int(max(256, cells * pitch))
    return side, int(1.2 * side)


# --- pitch and angle on synthetic grids (tolerance 0.2 %, target 0.5 %; measured <= 0.03 %)


@pytest.mark.parametrize("pitch", [8, 20, 55, 120])
def test_pitch_over_the_scale_range(pitch):
    img = grid_image(size_for(pitch), pitch, 7.0, 0.3, noise=0.02, texture=0.02, falloff=0.3)
    found, angle = estimate_pitch(img)
    assert found == pytest.approx(pitch, rel=2e-3)
    assert angle == pytest.approx(7.0, abs=0.1)


@pytest.mark.parametrize("angle", [0.0, 7.0, 30.0, -40.0])
def test_pitch_and_angle_for_any_rotation(angle):
    img = grid_image(size_for(20), 20, angle, 0.3, noise=0.02, texture=0.02, seed=1)
    found, found_angle = estimate_pitch(img)
    assert found == pytest.approx(20, rel=2e-3)
    assert found_angle == pytest.approx(angle, abs=0.1)


def test_angle_is_folded_into_the_open_closed_quarter():
    # rows at 60 degrees are columns at -30 degrees: the same grid
    img = grid_image(size_for(20), 20, 60.0, 0.3, seed=2)
    assert estimate_pitch(img)[1] == pytest.approx(-30.0, abs=0.1)


@pytest.mark.parametrize(
    ("pitch", "angle", "dot_frac"),
    [(20, 30.0, f) for f in (0.1, 0.2, 0.4, 0.6)] + [(55, -40.0, 0.1), (55, -40.0, 0.6)],
)
def test_pitch_for_any_dot_size(pitch, angle, dot_frac):
    # small dots on textured paper have stronger high harmonics than fundamentals, and
    # dots of 0.6 pitch a vanishing 2nd harmonic: neither may change the lattice found
    img = grid_image(size_for(pitch), pitch, angle, dot_frac, noise=0.02, texture=0.02, seed=3)
    found, found_angle = estimate_pitch(img)
    assert found == pytest.approx(pitch, rel=2e-3)
    assert found_angle == pytest.approx(angle, abs=0.2)


def test_resolution_is_pitch_over_printed_pitch():
    img = grid_image(size_for(24), 24, 5.0, 0.3, seed=4)
    assert estimate_resolution(img, pitch_mm=0.5) == pytest.approx(2 * estimate_pitch(img)[0])
    with pytest.raises(ValueError, match="pitch_mm"):
        estimate_resolution(img, pitch_mm=0.0)


# --- the grid covers only part of the image


def _partial(shape=(700, 800), pitch=20.0, angle=12.0, frac=0.35, seed=5):
    rng = np.random.default_rng(seed)
    grid = grid_image(shape, pitch, angle, frac, noise=0.02, seed=seed)
    clutter = np.clip(0.6 + 2 * ndi.gaussian_filter(rng.standard_normal(shape), 4), 0, 1)
    mask = np.zeros(shape, bool)
    rr, cc = polygon([150, 250, 560, 460], [250, 650, 560, 160], shape)  # a tilted quad
    mask[rr, cc] = True
    return np.where(mask, grid, clutter).astype(np.float32), mask


def test_pitch_and_dot_size_inside_a_mask():
    img, mask = _partial()
    pitch, angle = estimate_pitch(img, mask)
    assert pitch == pytest.approx(20.0, rel=2e-3)
    assert angle == pytest.approx(12.0, abs=0.1)
    assert estimate_dot_diameter(img, pitch, mask) == pytest.approx(7.0, rel=0.05)


def test_pitch_of_a_partial_grid_without_mask():
    # the clutter makes no lattice peaks, so the grid is still found, if less exactly
    img, _ = _partial()
    assert estimate_pitch(img)[0] == pytest.approx(20.0, rel=5e-3)


# --- dot diameter (tolerance 10 % for dots of 3 px or more; measured within 4 %)


@pytest.mark.parametrize(
    ("pitch", "dot_frac"),
    [(8, 0.4), (8, 0.6), (20, 0.2), (20, 0.6), (55, 0.1), (55, 0.4), (120, 0.1), (120, 0.6)],
)
def test_dot_diameter(pitch, dot_frac):
    img = grid_image(size_for(pitch, 6), pitch, 7.0, dot_frac, noise=0.02, texture=0.02, seed=6)
    found = estimate_dot_diameter(img, pitch)
    assert found == pytest.approx(dot_frac * pitch, rel=0.10)


def test_dot_diameter_is_insensitive_to_falloff_and_contrast_scale():
    img = grid_image(size_for(30), 30, -20.0, 0.4, falloff=0.5, seed=7)
    assert estimate_dot_diameter(img, 30) == pytest.approx(12.0, rel=0.05)
    assert estimate_dot_diameter(0.5 * img, 30) == pytest.approx(12.0, rel=0.05)


# --- nothing to find


def test_flat_image_raises():
    with pytest.raises(ValueError, match=NO_GRID):
        estimate_pitch(np.full((256, 300), 0.8, np.float32))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pure_noise_raises(seed):
    noise = np.random.default_rng(seed).random((480, 640)).astype(np.float32)
    with pytest.raises(ValueError, match=NO_GRID):
        estimate_pitch(noise)


@pytest.mark.parametrize("sigma", [(3, 3), (1, 8)])
def test_blurred_texture_raises(sigma):
    rng = np.random.default_rng(8)
    texture = 0.5 + ndi.gaussian_filter(rng.standard_normal((512, 512)), sigma)
    with pytest.raises(ValueError, match=NO_GRID):
        estimate_pitch(texture.astype(np.float32))


def test_empty_mask_raises():
    img = grid_image(size_for(20), 20)
    with pytest.raises(ValueError, match=NO_GRID):
        estimate_pitch(img, np.zeros(img.shape, bool))


def test_bad_inputs_raise():
    img = grid_image(size_for(20), 20)
    with pytest.raises(ValueError, match="2-D"):
        estimate_pitch(np.stack([img] * 3, axis=-1))
    with pytest.raises(ValueError, match="mask shape"):
        estimate_pitch(img, np.ones((10, 10), bool))
    with pytest.raises(ValueError, match="pitch_px"):
        estimate_dot_diameter(img, 1.0)


# --- real webcam photos of a printed 7 x 7 circle grid held by hand (with perspective)

# Measured by hand on each photo: median over the 49 dots of the equivalent diameter of
# the connected region darker than half-way between the surrounding paper and the dot's
# darkest pixel, around OpenCV's centre (9.0, 18.6 and 15.0 px: 0.43-0.49 of the pitch).
HAND_DIAMETER = {"circles1": 9.03, "circles5": 18.61, "circles13": 14.97}


def _opencv_centres(path: Path) -> np.ndarray:
    text = path.read_text()
    numbers = text.split("data: [")[1].split("]")[0].replace(",", " ").split()
    return np.array(numbers, float).reshape(7, 7, 2)[..., ::-1]  # OpenCV (x, y) -> (row, col)


def _photo(shared_data: Path, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    photo = shared_data / WEBCAM / f"{name}.png"
    dat = shared_data / WEBCAM / f"circles_corners{name.removeprefix('circles')}.dat"
    for path in (photo, dat):
        assert path.is_file(), f"{path} is missing from the shared data"
    from imageio.v3 import imread

    img = imread(photo).astype(np.float32) / 255
    grid = _opencv_centres(dat)
    pts = grid.reshape(-1, 2)
    nn = np.median(cKDTree(pts).query(pts, k=2)[0][:, 1])
    # the ROI a user would draw: the dots' hull plus half a pitch of paper
    mask = np.zeros(img.shape, bool)
    mask[polygon(*pts[ConvexHull(pts).vertices].T, img.shape)] = True
    return img, ndi.binary_dilation(mask, iterations=int(0.5 * nn)), grid


@pytest.mark.parametrize("name", sorted(HAND_DIAMETER))
def test_webcam_pitch_angle_and_dot_size(shared_data, name):
    img, mask, grid = _photo(shared_data, name)
    pitch, angle = estimate_pitch(img, mask)
    # Perspective makes the steps vary by up to 40 % within a photo, so the reference is
    # their mean: all 84 row and column steps between OpenCV's centres (the median
    # nearest-neighbour distance is the shorter axis' step, 21 % below it in circles5).
    steps = np.r_[np.diff(grid, axis=0).reshape(-1, 2), np.diff(grid, axis=1).reshape(-1, 2)]
    assert pitch == pytest.approx(np.hypot(*steps.T).mean(), rel=0.02)
    row_steps = np.diff(grid, axis=1).reshape(-1, 2)
    row_angle = np.degrees(np.arctan2(row_steps[:, 0], row_steps[:, 1])).mean()
    assert angle == pytest.approx(row_angle, abs=1.0)
    diameter = estimate_dot_diameter(img, pitch, mask)
    assert 0.38 * pitch < diameter < 0.55 * pitch
    assert diameter == pytest.approx(HAND_DIAMETER[name], rel=0.05)
