"""Perspective bias of dot centres: closed form against a rendered view, and the webcam.

A grid of large dots is rendered exactly through a homography (each pixel supersampled
and mapped back to the plane), so the rendered dots are true images of circles,
perspective bias included (:mod:`.synth_camera` renders each dot with its local affine
map and leaves the bias out).
"""

import numpy as np
import pytest
from test_geometry import _opencv_centres, webcam_files

from napari_paperstrain.engine.detect import refine_subpixel
from napari_paperstrain.engine.geometry import (
    apply_homography,
    correct_perspective_bias,
    ellipse_centres,
    find_grid,
    fit_homography,
    perspective_bias,
)
from napari_paperstrain.engine.io import read_frame

SHAPE = (240, 320)
PITCH_PX = 36.0  # at the image centre
DOT_MM = 0.44  # dot diameter over pitch, as on OpenCV's circle grid
NODES = np.stack(np.mgrid[0:5, 0:7], axis=-1).astype(float)


def _tilted_homography(tilt_deg: float, focal_px: float = 300.0) -> np.ndarray:
    """Plane (y, x) mm to image px: a pinhole turned about the image rows' axis."""
    a = np.radians(tilt_deg)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    k = np.array([[focal_px, 0, (SHAPE[0] - 1) / 2], [0, focal_px, (SHAPE[1] - 1) / 2], [0, 0, 1]])
    s = PITCH_PX / focal_px  # 1 mm is PITCH_PX px at the centre, the sample 1 unit away
    centre = np.array([[1, 0, -2.0], [0, 1, -3.0], [0, 0, 1]])  # node (2, 3) on the axis
    return k @ np.column_stack([rot[:, 0] * s, rot[:, 1] * s, [0, 0, 1.0]]) @ centre


def _render(matrix: np.ndarray, supersample: int = 6) -> np.ndarray:
    """Dark discs of DOT_MM on bright paper, each pixel's area averaged."""
    ss = supersample
    y, x = np.mgrid[0 : SHAPE[0] * ss, 0 : SHAPE[1] * ss]
    p = np.stack([(y + 0.5) / ss - 0.5, (x + 0.5) / ss - 0.5], axis=-1)
    plane = apply_homography(np.linalg.inv(matrix), p)
    inside = np.hypot(*(plane - np.round(plane)).transpose(2, 0, 1)) <= DOT_MM / 2
    image = 1.0 - 0.8 * inside
    return image.reshape(SHAPE[0], ss, SHAPE[1], ss).mean(axis=(1, 3))


def test_conic_centre_is_where_the_rendered_ellipse_is_and_correction_fixes_the_mapping():
    h = _tilted_homography(35.0)
    projected = apply_homography(h, NODES)
    predicted = ellipse_centres(h, NODES, DOT_MM / 2)
    found, ok, _ = refine_subpixel(_render(h), projected.reshape(-1, 2), 0.5 * DOT_MM * 36, 36)
    found = found.reshape(NODES.shape)
    assert ok.all()
    bias = np.abs(found - projected).max()
    # The measured centres are the ellipses' (within the render's 6x6 supersampling),
    # not the projected circle centres, by 0.15 px here.
    assert np.abs(found - predicted).max() < 0.02 and bias > 0.12
    assert np.abs(perspective_bias(h, NODES, DOT_MM / 2) - (predicted - projected)).max() < 1e-12
    # The bias is nearly projective itself: it barely shows in the residual, but moves
    # the fitted homography, which the correction puts back.
    plain = fit_homography(found, 1.0, SHAPE)
    fixed = correct_perspective_bias(found, 1.0, DOT_MM, SHAPE)
    assert plain.residual_px < 0.02 and fixed.residual_px < 0.02
    assert np.abs(plain.to_image(NODES) - projected).max() > 0.12
    assert np.abs(fixed.homography.to_image(NODES) - projected).max() < 0.02
    assert 1 < fixed.iterations < 10
    assert fixed.homography.tilt_deg().total == pytest.approx(35.0, abs=0.1)


def test_no_bias_without_perspective_and_bad_input():
    affine = np.array([[30.0, 2.0, 10.0], [-1.0, 28.0, 5.0], [0, 0, 1]])
    assert np.abs(perspective_bias(affine, NODES, 0.3)).max() < 1e-12
    grid = apply_homography(affine, NODES)
    grid[1, 1] = np.nan
    fixed = correct_perspective_bias(grid, 1.0, 0.4)
    assert np.isnan(fixed.positions[1, 1]).all() and np.abs(fixed.bias[0, 0]).max() < 1e-12
    with pytest.raises(ValueError, match="between 0 and the pitch"):
        correct_perspective_bias(grid, 1.0, 1.5)
    with pytest.raises(ValueError, match="image shape"):
        correct_perspective_bias(grid, 1.0, 0.4, lens_distortion=True)


# Measured 2026-12 (dot diameter from find_grid, over the pitch): max bias 0.004, 0.11,
# 0.05 px; the residuals 0.066 / 0.199 / 0.571 px (lens on 5 and 13) change by < 0.001.
WEBCAM_BIAS = {1: (False, 0.02), 5: (True, 0.15), 13: (True, 0.08)}


@pytest.mark.parametrize("index", sorted(WEBCAM_BIAS))
def test_perspective_bias_does_not_explain_the_webcam_residuals(shared_data, index):
    path, dat = webcam_files(shared_data, f"circles{index}.png", f"circles_corners{index}.dat")
    image = read_frame(path)
    ref = _opencv_centres(dat)
    found = find_grid(image)  # the automatic set-up: the whole 7 x 7 grid
    grid = found.positions
    assert grid.shape == ref.shape and np.abs(grid - ref).max() < 0.5
    dot_mm = found.dot_px / found.pitch_px
    lens, bound = WEBCAM_BIAS[index]
    fixed = correct_perspective_bias(grid, 1.0, dot_mm, image.shape, lens_distortion=lens)
    assert 0 < np.abs(fixed.bias).max() < bound
    assert abs(fixed.residual_px - fixed.residual_before_px) < 0.005
    # OpenCV's blob centres are ellipse centres too: they fit no better than ours.
    assert fit_homography(ref, 1.0, image.shape).residual_px > 0.9 * fixed.residual_before_px
