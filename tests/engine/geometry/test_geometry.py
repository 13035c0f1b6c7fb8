"""Camera geometry: homography, tilt, lens distortion and automatic ROI.

Synthetic sequences are rendered through a tilted pinhole camera (5 and 15 degrees) or a
1 % barrel lens; real photographs are the hand-held OpenCV 7x7 circle grid.
"""

import re
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from napari_paperstrain.engine import DotGeometry, Parameters, analyze, setup_first_frame
from napari_paperstrain.engine.detect import detect_dots, refine_subpixel
from napari_paperstrain.engine.geometry import (
    assign_projective,
    estimate_distortion,
    fit_homography,
    predict_nodes,
    propose_roi,
    quality_report,
)
from napari_paperstrain.engine.grid import grid_nodes, order_corners
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.engine.strain import StrainResult, scale_from_grid
from napari_paperstrain.engine.synth import Camera, Motion, PaperSpec, make_camera_sequence
from napari_paperstrain.engine.track import Tracker

SPEC = PaperSpec(texture=0.0, noise_sigma=0.002, seed=3)  # 12 x 16 dots, 24 px/mm
CAMERAS = {
    "tilt5": Camera(tilt_x_deg=5.0),
    "tilt15": Camera(tilt_x_deg=15.0),
    # About the other axis the pipeline's bilinear first-frame grid fails (test below).
    "tilt15y": Camera(tilt_y_deg=15.0),
    "barrel": Camera(k1=-0.01),  # 1 % barrel at the image corners
}
# Stretch along the rows seen 15 degrees about y moves the markers along the tilt axis,
# where the scale does not change: one scale errs by only ~45 microstrain there.
CASES = [(c, k) for c in CAMERAS for k in ("stretch", "rigid") if (c, k) != ("tilt15y", "stretch")]
TOLERANCE = {"stretch": 50e-6, "rigid": 20e-6}
#: Below the ``shared_data`` fixture's folder (the tests skip only when it is absent).
WEBCAM = Path("dot_grids") / "circles_7x7_webcam"


def webcam_files(shared_data: Path, *names: str) -> list[Path]:
    """The named files of the webcam's grid photos; a missing one fails the test."""
    paths = [shared_data / WEBCAM / name for name in names]
    for path in paths:
        assert path.is_file(), f"{path} is missing from the shared data"
    return paths


def _motions(kind: str, n: int = 4) -> list[Motion]:
    out = []
    for f in np.linspace(0.0, 1.0, n):
        if kind == "stretch":
            # 4 % along the rows, Poisson 0.3, the bottom jaw still (as in demo_sequence).
            e = 0.04 * f
            out.append(Motion(np.diag([1 + e, 1 - 0.3 * e]), np.array([-e * 0.45 * 264, 0.0])))
        else:
            a = np.radians(0.3 * f)
            rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            out.append(Motion(rot, np.array([12.0, -8.0]) * f))
    return out


def _track(frames, first: np.ndarray) -> np.ndarray:
    """Later frames tracked from a given first-frame grid (pipeline.iter_analyze's Tracker)."""
    res, dot = SPEC.res_px_per_mm, SPEC.dot_mm
    ok = np.isfinite(first).all(-1)
    strength = np.full(ok.shape, np.nan)
    strength[ok] = refine_subpixel(frames[0], first[ok], 0.5 * dot * res, res)[2]
    threshold = detect_dots(frames[0], res, dot).threshold
    tracker = Tracker(
        first, ok, strength, dots=DotGeometry(res, SPEC.pitch_mm, dot, threshold), image=frames[0]
    )
    return np.stack([first] + [tracker.step(frame)[0] for frame in frames[1:]])


@cache
def _case(camera: str, kind: str):
    """(sequence, tracked positions (F, R, C, 2) px) of one camera and motion."""
    seq = make_camera_sequence(SPEC, CAMERAS[camera], _motions(kind))
    if camera == "tilt15y":
        # The pipeline's bilinear first-frame grid fails here (see the test below).
        det = detect_dots(seq.frames[0], SPEC.res_px_per_mm, SPEC.dot_mm)
        first = assign_projective(seq.corners, det.positions, SPEC.pitch_px).positions
        return seq, _track(seq.frames, first)
    params = Parameters(res_px_per_mm=SPEC.res_px_per_mm, dot_mm=SPEC.dot_mm)
    return seq, analyze(seq.frames, seq.corners, params).positions


def _errors(strain: StrainResult, seq) -> float:
    return max(
        np.abs(strain.mean_x - seq.true_strain_x).max(),
        np.abs(strain.mean_y - seq.true_strain_y).max(),
    )


@pytest.mark.parametrize(("camera", "kind"), CASES)
def test_corrected_strains_match_truth_and_single_scale_does_not(camera, kind):
    seq, pos = _case(camera, kind)
    assert np.isfinite(pos).all() and np.abs(pos - seq.true_positions).max() < 0.05
    lens = estimate_distortion(pos[0], SPEC.pitch_mm, SPEC.shape)
    plane = lens.homography.to_plane(lens.undistort(pos))
    corrected = _errors(StrainResult.compute(plane, 1.0, np.zeros(2), 2), seq)
    single = StrainResult.compute(pos, scale_from_grid(pos[0], SPEC.pitch_mm), pos[0, 0, 0], 2)
    uncorrected = _errors(single, seq)
    assert corrected < TOLERANCE[kind], f"{camera} {kind}: {corrected * 1e6:.1f} microstrain"
    assert uncorrected > TOLERANCE[kind], f"{camera} {kind}: {uncorrected * 1e6:.1f}"


def test_bilinear_first_frame_fails_at_15_degrees_and_projective_nodes_do_not():
    seq, _ = _case("tilt15y", "rigid")
    truth = seq.true_positions[0]
    bilinear = grid_nodes(seq.corners, *truth.shape[:2])
    assert np.abs(predict_nodes(seq.corners, *truth.shape[:2]) - truth).max() < 1e-9
    assert np.abs(bilinear - truth).max() > 0.5 * SPEC.pitch_px  # beyond the match radius
    params = Parameters(res_px_per_mm=SPEC.res_px_per_mm, dot_mm=SPEC.dot_mm)
    first = setup_first_frame(seq.frames[0], seq.corners, params).assignment
    wrong = ~first.valid | (np.linalg.norm(first.positions - truth, axis=-1) > 1.0)
    assert wrong.any()
    det = detect_dots(seq.frames[0], SPEC.res_px_per_mm, SPEC.dot_mm)
    projective = assign_projective(seq.corners, det.positions, SPEC.pitch_px)
    assert projective.valid.all() and np.abs(projective.positions - truth).max() < 0.05


@pytest.mark.parametrize("camera", ["tilt5", "tilt15", "tilt15y"])
def test_homography_maps_to_the_sample_plane_and_gives_the_tilt(camera):
    seq = make_camera_sequence(SPEC, CAMERAS[camera], _motions("rigid", 2))
    hom = fit_homography(seq.true_positions[0], SPEC.pitch_mm, SPEC.shape)
    assert hom.residual_px < 1e-6 and hom.inliers.all()
    assert np.abs(hom.to_plane(seq.true_positions) - seq.true_mm).max() < 1e-6
    assert np.abs(hom.to_image(hom.to_plane(seq.true_positions)) - seq.true_positions).max() < 1e-6
    tilt, cam = hom.tilt_deg(), CAMERAS[camera]
    assert tilt.focal_estimated and tilt.focal_px == pytest.approx(np.hypot(*SPEC.shape), rel=1e-4)
    assert tilt.about_x == pytest.approx(cam.tilt_x_deg, abs=1e-3)
    assert tilt.about_y == pytest.approx(cam.tilt_y_deg, abs=1e-3)
    assert tilt.total == pytest.approx(max(cam.tilt_x_deg, cam.tilt_y_deg), abs=1e-3)
    report = quality_report(seq.true_positions[0], SPEC.pitch_mm, SPEC.shape)
    assert any("optical axis" in w for w in report["warnings"])
    ok = quality_report(seq.true_positions[0], 1.0, SPEC.shape, homography_corrected=True)
    assert ok["warnings"] == [] and ok["scale_gradient_per_mm"] > 1e-3


def test_distortion_is_recovered_and_inverted():
    seq = make_camera_sequence(SPEC, CAMERAS["barrel"], _motions("rigid", 2))
    truth = seq.true_positions[0]
    raw = fit_homography(truth, SPEC.pitch_mm, SPEC.shape)
    lens = estimate_distortion(truth, SPEC.pitch_mm, SPEC.shape)
    assert lens.k1 == pytest.approx(-0.01, abs=2e-5)
    assert max(abs(lens.k2), abs(lens.p1), abs(lens.p2)) < 2e-5
    assert raw.residual_px > 0.1 and lens.homography.residual_px < 1e-3
    assert lens.max_shift_px(SPEC.shape) == pytest.approx(0.01 * np.hypot(*SPEC.shape) / 2, 0.01)
    assert np.abs(lens.distort(lens.undistort(truth)) - truth).max() < 1e-9
    report = quality_report(truth, SPEC.pitch_mm, SPEC.shape)
    assert any("lens distortion" in w for w in report["warnings"])
    assert quality_report(truth, 1.0, SPEC.shape, lens)["warnings"] == []


def test_gross_outlier_and_missing_nodes():
    seq = make_camera_sequence(SPEC, CAMERAS["tilt5"], _motions("rigid", 2))
    grid = seq.true_positions[0].copy()
    grid[4, 6] += 0.3 * SPEC.pitch_px  # a fibre taken for the dot
    grid[:, 0] = np.nan
    hom = fit_homography(grid, SPEC.pitch_mm, SPEC.shape)
    assert not hom.inliers[4, 6] and hom.inliers.sum() == 12 * 15 - 1
    assert hom.residual_px < 1e-6
    report = quality_report(grid, SPEC.pitch_mm, SPEC.shape, homography_corrected=True)
    assert report["empty_cols"] == [0] and report["missing_nodes"] == 12
    assert any(w.startswith("12 grid dots are missing") for w in report["warnings"])
    grid[:, 0] = seq.true_positions[0][:, 0]
    grid[7, 7] = np.nan
    one = quality_report(grid, SPEC.pitch_mm, SPEC.shape, homography_corrected=True)
    assert any(w.startswith("1 grid dot is missing (rows [7]") for w in one["warnings"])


def _opencv_centres(path: Path) -> np.ndarray:
    numbers = re.findall(r"[-+]?\d+\.\d+e[-+]\d+", path.read_text().split("data:")[1])
    return np.array(numbers, float).reshape(7, 7, 2)[..., ::-1]


# RMS residual bounds (px) of the grid fit on the real photos: the homography alone on
# the small central grid of photo 1; after the lens fit on 5 and 13, whose grids reach
# the strongly distorted edge of the webcam's view (measured 0.066, 0.199, 0.571). Photo
# 13 keeps a smooth 0.5 px that neither the perspective bias of the dot centres
# (test_perspective_bias.py) nor one lens fitted to all three photos explains: a board
# that is not flat.
REAL = {1: (False, 0.3), 5: (True, 0.3), 13: (True, 0.6)}


@pytest.mark.parametrize("index", sorted(REAL))
def test_webcam_photos(shared_data, index):
    photo, dat = webcam_files(shared_data, f"circles{index}.png", f"circles_corners{index}.dat")
    image = read_frame(photo)
    ref = _opencv_centres(dat)
    opencv_corners = order_corners(np.array([ref[0, 0], ref[0, -1], ref[-1, -1], ref[-1, 0]]))
    first = setup_first_frame(image, opencv_corners, Parameters(base_m=1)).assignment
    assert first.valid.all()
    lens_needed, bound = REAL[index]
    hom = fit_homography(first.positions, 1.0, image.shape)
    lens = estimate_distortion(first.positions, 1.0, image.shape)
    assert (lens.homography if lens_needed else hom).residual_px < bound
    assert hom.residual_px > 0.5 if lens_needed else hom.residual_px < 0.3
    tilt = lens.homography.tilt_deg()
    assert 0 < tilt.total < 60
    report = quality_report(first.positions, 1.0, image.shape)
    assert any("optical axis" in w for w in report["warnings"])  # every photo is tilted
    corners = propose_roi(image)
    assert np.abs(corners - opencv_corners).max() < 2.0
