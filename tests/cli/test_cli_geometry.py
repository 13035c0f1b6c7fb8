"""``paperstrain analyze`` with camera geometry: proposed ROI, --geometry, quality report."""

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
import tifffile

from napari_paperstrain.cli import calibrated_lens, main
from napari_paperstrain.engine import synth
from napari_paperstrain.engine.synth import (
    Camera,
    Motion,
    PaperSpec,
    make_camera_sequence,
    render_chessboard,
    render_frame,
)

# Below the ``shared_data`` fixture's folder (the tests skip only when it is absent).
WEBCAM = Path("dot_grids") / "circles_7x7_webcam"
CHESS = Path("chessboards")


def _shared_file(shared_data: Path, *parts: str | Path) -> Path:
    """A file of the shared data; a missing one fails the test."""
    path = shared_data.joinpath(*parts)
    assert path.is_file(), f"{path} is missing from the shared data"
    return path


def _write(frames, folder: Path) -> Path:
    folder.mkdir()
    for i, frame in enumerate(frames):
        tifffile.imwrite(folder / f"IMG_{i + 1}.tif", np.round(frame * 65535).astype(np.uint16))
    return folder


def _roi(corners) -> str:
    return ",".join(f"{v:.2f}" for v in np.asarray(corners).ravel())


def _run(args: list[str], out: Path) -> dict:
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    return json.loads((out / "summary.json").read_text())


def _strains(out: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(out / "strain.csv") as f:
        rows = list(csv.DictReader(f))
    return tuple(np.array([float(r[k]) for r in rows]) for k in ("mean_strain_x", "mean_strain_y"))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=4)
    return seq, _write(seq.frames, tmp_path_factory.mktemp("demo") / "frames")


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    """12 x 16 dots seen 15 degrees from the normal, stretched 0 to 3 % along the rows.

    The bottom rows stay nearly still (the moving jaw above), so the sample moves across
    the view as in a tensile test.
    """
    spec = PaperSpec(texture=0.0, noise_sigma=0.002, seed=3)
    height = (spec.n_rows - 1) * spec.pitch_px
    motions = [
        Motion(np.diag([1 + e, 1 - 0.3 * e]), np.array([-0.45 * e * height, 0.0]))
        for e in (0.0, 0.01, 0.02, 0.03)
    ]
    seq = make_camera_sequence(spec, Camera(tilt_x_deg=15.0), motions)
    return seq, _write(seq.frames, tmp_path_factory.mktemp("tilted") / "frames")


def test_without_roi_the_proposed_corners_give_the_same_analysis(demo, tmp_path, capsys):
    seq, folder = demo
    proposed = _run(["analyze", str(folder)], tmp_path / "proposed")
    assert "ROI proposed from the grid (15 x 12 dots)" in capsys.readouterr().out
    assert proposed["roi_source"] == "proposed" and proposed["roi_proposed_grid"] == [15, 12]
    assert np.abs(np.array(proposed["roi_proposed_px"]) - seq.corners).max() < 0.1
    given = _run(["analyze", str(folder), "--roi", _roi(seq.corners)], tmp_path / "given")
    assert given["roi_source"] == "given" and "roi_proposed_px" not in given
    for a, b in zip(_strains(tmp_path / "proposed"), _strains(tmp_path / "given"), strict=True):
        np.testing.assert_array_equal(a, b)
    # The quality report is always there; a straight-on view with paper texture passes.
    q = given["quality"]
    assert q["geometry"] == "scale" and q["tilt_deg"]["total"] < 0.5
    assert q["residual_px"] < 0.1 and q["warnings"] == []
    assert abs(q["strain_change"]["projective_vs_scale"]) < 20e-6
    assert given["parameters_given"]["geometry"] == "scale"


def test_tilted_view_warns_with_one_scale_and_is_corrected_by_the_homography(
    tilted, tmp_path, capsys
):
    seq, folder = tilted
    roi = _roi(seq.corners)
    scale = _run(["analyze", str(folder), "--roi", roi, "--base-m", "2"], tmp_path / "scale")
    err = capsys.readouterr().err
    assert "warning: the optical axis is 15.0 deg" in err
    assert scale["quality"]["tilt_deg"]["about_x"] == pytest.approx(15.0, abs=0.05)
    sx, sy = _strains(tmp_path / "scale")
    single = max(np.abs(sx - seq.true_strain_x).max(), np.abs(sy - seq.true_strain_y).max())
    assert single > 500e-6  # measured 3244 microstrain (Poisson 0.22 for 0.30)
    change = scale["quality"]["strain_change"]["projective_vs_scale"]
    assert change == pytest.approx(single, rel=0.02)
    # No corners given: found on the tilted view as well.
    summary = _run(["analyze", str(folder), "--geometry", "projective"], tmp_path / "proj")
    assert summary["roi_source"] == "proposed" and summary["roi_proposed_grid"] == [12, 16]
    assert summary["quality"]["warnings"] == [] and "warning" not in capsys.readouterr().err
    assert summary["quality"]["residual_px"] < 0.01
    sx, sy = _strains(tmp_path / "proj")
    error = max(np.abs(sx - seq.true_strain_x).max(), np.abs(sy - seq.true_strain_y).max())
    assert error < 50e-6, f"{error * 1e6:.1f} microstrain"


def test_lens_calibrated_on_another_photo(tmp_path, capsys):
    spec = PaperSpec(texture=0.0, noise_sigma=0.002, seed=3)
    barrel = Camera(k1=-0.01)  # 1 % at the image corners
    # The calibration photo: a 14 x 19 grid filling the view of the same camera.
    big = PaperSpec(texture=0.0, noise_sigma=0.002, seed=5, n_rows=14, n_cols=19)
    photo = make_camera_sequence(big, barrel, [Motion()]).frames[0]
    calibration = _write([photo], tmp_path / "calibration") / "IMG_1.tif"
    height = (spec.n_rows - 1) * spec.pitch_px
    motions = [
        Motion(np.diag([1 + e, 1 - 0.3 * e]), np.array([-0.45 * e * height, 0.0]))
        for e in (0.0, 0.02, 0.04)
    ]
    seq = make_camera_sequence(spec, barrel, motions)
    folder = _write(seq.frames, tmp_path / "frames")
    args = ["analyze", str(folder), "--geometry", "projective", "--lens-from", str(calibration)]
    summary = _run(args, tmp_path / "out")
    assert "lens calibrated on IMG_1.tif (dots, 14 x 19 dots): k1 -0.00" in capsys.readouterr().out
    assert summary["lens_from"] == str(calibration)
    assert summary["parameters_given"]["lens_coefficients"][0] == pytest.approx(-0.01, abs=1e-4)
    q = summary["quality"]
    assert q["lens_calibrated"] and q["warnings"] == []
    assert q["strain_change"]["lens"] > 50e-6  # what the lens would have cost
    sx, sy = _strains(tmp_path / "out")
    error = max(np.abs(sx - seq.true_strain_x).max(), np.abs(sy - seq.true_strain_y).max())
    assert error < 50e-6, f"{error * 1e6:.1f} microstrain"


def test_lens_calibrated_on_a_chessboard_photo(tmp_path, capsys):
    spec = PaperSpec(texture=0.0, noise_sigma=0.002, seed=3)
    barrel = Camera(k1=-0.01)
    board = render_chessboard(spec, barrel)  # 16 x 22 squares filling the same view
    calibration = _write([board.image], tmp_path / "calibration") / "IMG_1.tif"
    height = (spec.n_rows - 1) * spec.pitch_px
    motions = [
        Motion(np.diag([1 + e, 1 - 0.3 * e]), np.array([-0.45 * e * height, 0.0]))
        for e in (0.0, 0.04)
    ]
    seq = make_camera_sequence(spec, barrel, motions)
    folder = _write(seq.frames, tmp_path / "frames")
    args = ["analyze", str(folder), "--geometry", "projective", "--lens-from", str(calibration)]
    summary = _run(args, tmp_path / "out")
    out, err = capsys.readouterr()
    assert "lens calibrated on IMG_1.tif (chessboard, 15 x 21 inner corners): k1 -0.0100" in out
    # No geometry warning; the two frames are too few for a Poisson fit, which is said.
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "the Poisson fit needs 3 or more" in warnings[0]
    assert summary["parameters_given"]["lens_coefficients"][0] == pytest.approx(-0.01, abs=2e-4)
    sx, sy = _strains(tmp_path / "out")
    error = max(np.abs(sx - seq.true_strain_x).max(), np.abs(sy - seq.true_strain_y).max())
    assert error < 50e-6, f"{error * 1e6:.1f} microstrain"
    # A photograph of another size has another lens frame (centre, half-diagonal).
    small = _write([board.image[:240, :320]], tmp_path / "small") / "IMG_1.tif"
    args = ["analyze", str(folder), "--geometry", "projective", "--lens-from", str(small)]
    assert main([*args, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "the photograph is 240 x 320 px and the frames 360 x 480" in err


def test_small_real_chessboard_warns_that_the_lens_is_extrapolated(shared_data, capsys):
    lab = _shared_file(shared_data, CHESS, "chess_11x7_lab", "imgleft_image_00.tif")
    left12 = _shared_file(shared_data, CHESS, "chess_9x6", "left12.jpg")
    stream = io.StringIO()
    k = calibrated_lens(str(lab), 1.0, None, stream)
    assert len(k) == 4
    assert "(chessboard, 7 x 11 inner corners)" in capsys.readouterr().out
    assert "the calibration chessboard covers 2% of the view" in stream.getvalue()
    stream = io.StringIO()
    calibrated_lens(str(left12), 1.0, (480, 640), stream)
    assert "(chessboard, 9 x 6 inner corners)" in capsys.readouterr().out
    assert stream.getvalue() == ""  # 25 % of the view


def test_webcam_photo_with_automatic_setup_and_lens(shared_data, tmp_path):
    photo = _shared_file(shared_data, WEBCAM, "circles5.png")
    args = ["analyze", str(photo), "--geometry", "projective"]
    summary = _run([*args, "--lens-distortion", "--base-m", "1"], tmp_path / "out")
    assert summary["roi_source"] == "proposed" and summary["roi_proposed_grid"] == [7, 7]
    assert summary["markers_found"] == 49
    q = summary["quality"]
    assert q["residual_px"] < 0.3 and q["residual_raw_px"] > 0.5  # the lens is needed
    assert 10 < q["tilt_deg"]["total"] < 60 and q["distortion_px"] > 5
    assert set(q["mapping"]["lens"]) >= {"k1", "k2", "p1", "p2"}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--lens-distortion"], "needs geometry 'projective'"),
        (["--no-grid"], "no --roi given and the grid could not be found"),
        (["--blank"], "IMG_1.tif: decodes to a constant image"),  # a frame error, not the ROI's
        (["--geometry", "projective", "--lens-from", "{blank}"], "--lens-from"),
    ],
)
def test_bad_geometry_input_gives_one_line(demo, tmp_path, capsys, extra, message):
    _, folder = demo
    blank = _write([np.full((120, 160), 0.8)], tmp_path / "blank")
    noise = np.add.outer(np.linspace(0.7, 0.9, 120), np.zeros(160))  # shaded paper, no dots
    if extra in (["--blank"], ["--no-grid"]):
        folder = blank if extra == ["--blank"] else _write([noise], tmp_path / "shaded")
        extra = []
    extra = [a.format(blank=blank / "IMG_1.tif") for a in extra]
    assert main(["analyze", str(folder), *extra, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_a_proposed_grid_too_small_to_measure_on_is_refused(tmp_path, capsys):
    spec = PaperSpec(n_rows=4, n_cols=6, texture=0.0, noise_sigma=0.002, seed=3)
    folder = _write([render_frame(spec)], tmp_path / "small")
    assert main(["analyze", str(folder), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "the grid found automatically is only 4 x 6 dots, too few" in err
    assert not (tmp_path / "o").exists()
