"""The camera geometry inside the analysis: Parameters(geometry=..., lens_distortion=...).

The same tilted (5 and 15 degrees) and barrel (1 % at the corners) sequences as
test_geometry.py, run through :func:`~napari_paperstrain.engine._pipeline.analyze` with
the default single scale and with the projective mapping.
"""

from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from test_geometry import CAMERAS, SPEC, _motions

from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.engine.geometry import geometry_report, lens_from_image
from napari_paperstrain.engine.synth import Motion, make_camera_sequence

TOLERANCE = {"stretch": 50e-6, "rigid": 20e-6}
# Smallest error of the single scale (eq. 4) on each sequence; about half of what it
# measures (2026-12: tilt5 1449 / 3480, tilt15 4368 / 10280, tilt15y - / 6915, barrel
# 82 / 61 microstrain). The rigid motion moves the sample 0.6 mm across the view, so a
# tilt shows as strain; the 15 degree tilt about y with a stretch along y is left out:
# its bilinear first-frame grid already loses dots (test_geometry.py).
UNCORRECTED = {
    ("tilt5", "stretch"): 700e-6,
    ("tilt5", "rigid"): 1700e-6,
    ("tilt15", "stretch"): 2000e-6,
    ("tilt15", "rigid"): 5000e-6,
    ("tilt15y", "rigid"): 3000e-6,
    ("barrel", "stretch"): 60e-6,
    ("barrel", "rigid"): 40e-6,
}
CASES = [(c, k) for c in CAMERAS for k in ("stretch", "rigid")]


@cache
def _sequence(camera: str, kind: str):
    return make_camera_sequence(SPEC, CAMERAS[camera], _motions(kind))


def _params(**kw) -> Parameters:
    return Parameters(res_px_per_mm=SPEC.res_px_per_mm, dot_mm=SPEC.dot_mm, **kw)


def _error(a, seq) -> float:
    """Largest mean-strain error over the frames and both directions (fraction)."""
    return float(
        max(
            np.abs(a.strain.mean_x - seq.true_strain_x).max(),
            np.abs(a.strain.mean_y - seq.true_strain_y).max(),
        )
    )


@pytest.mark.parametrize(("camera", "kind"), CASES)
def test_projective_analysis_gives_true_strains(camera, kind):
    seq = _sequence(camera, kind)
    lens = camera == "barrel"
    a = analyze(seq.frames, seq.corners, _params(geometry="projective", lens_distortion=lens))
    assert a.valid.all() and np.abs(a.positions - seq.true_positions).max() < 0.05
    error = _error(a, seq)
    assert error < TOLERANCE[kind], f"{camera} {kind}: {error * 1e6:.1f} microstrain"
    # The homography maps node (0, 0) of frame 0 to (0, 0) mm, along the grid's axes.
    assert np.abs(a.strain.positions_mm - seq.true_mm).max() < 2e-3
    if (camera, kind) in UNCORRECTED:
        single = _error(analyze(seq.frames, seq.corners, _params()), seq)
        assert single > UNCORRECTED[camera, kind], f"{camera} {kind}: {single * 1e6:.1f}"


@pytest.mark.parametrize("kind", ["stretch", "rigid"])
def test_barrel_needs_the_lens_on_top_of_the_homography(kind):
    seq = _sequence("barrel", kind)
    hom = analyze(seq.frames, seq.corners, _params(geometry="projective"))
    assert hom.mapping.lens is None
    assert _error(hom, seq) > UNCORRECTED["barrel", kind]  # 83 / 58 microstrain measured
    report = geometry_report(hom)
    assert any("lens distortion" in w for w in report["warnings"])
    lens = analyze(seq.frames, seq.corners, _params(geometry="projective", lens_distortion=True))
    assert lens.mapping.lens.k1 == pytest.approx(-0.01, abs=1e-4)
    report = geometry_report(lens)
    assert report["warnings"] == [] and report["distortion_px"] > 2.9  # 1 % of 300 px
    # What the correction changes is what it removes from the error.
    assert report["strain_change"]["lens"] == pytest.approx(_error(hom, seq), abs=15e-6)


def test_lens_calibrated_on_another_photo_corrects_the_sequence():
    # The calibration photo: a larger grid (14 x 19 dots) filling the same camera's view.
    big = replace(SPEC, n_rows=14, n_cols=19, seed=5)
    photo = make_camera_sequence(big, CAMERAS["barrel"], [Motion()]).frames[0]
    lens = lens_from_image(photo)
    assert lens.k1 == pytest.approx(-0.01, abs=1e-4) and lens.residual_px < 0.01
    for kind in ("stretch", "rigid"):
        seq = _sequence("barrel", kind)
        k = tuple(lens.coefficients)
        a = analyze(seq.frames, seq.corners, _params(geometry="projective", lens_coefficients=k))
        assert _error(a, seq) < TOLERANCE[kind], f"{kind}: {_error(a, seq) * 1e6:.1f}"
        report = geometry_report(a)
        assert report["lens_calibrated"] and report["warnings"] == []
        assert report["mapping"]["lens"]["k1"] == lens.k1


def test_report_of_a_single_scale_on_a_tilted_view_warns_and_says_how_much():
    seq = _sequence("tilt15", "stretch")
    a = analyze(seq.frames, seq.corners, _params())
    assert a.mapping is None
    report = geometry_report(a)
    assert report["geometry"] == "scale" and report["tilt_deg"]["total"] == pytest.approx(15, 0.01)
    assert any("optical axis" in w for w in report["warnings"])
    # The homography would change the mean strains by the single scale's own error.
    assert report["strain_change"]["projective_vs_scale"] == pytest.approx(_error(a, seq), 0.01)
    corrected = geometry_report(analyze(seq.frames, seq.corners, _params(geometry="projective")))
    assert corrected["warnings"] == [] and corrected["residual_px"] < 0.01
    assert len(corrected["mapping"]["homography_mm_to_px"]) == 3


def test_default_analysis_is_unchanged():
    seq = _sequence("tilt5", "stretch")
    a = analyze(seq.frames[:2], seq.corners, Parameters())
    assert a.params.geometry == "scale" and a.params.lens_distortion is False
    assert a.mapping is None and a.first.image_shape == SPEC.shape
    # Eq. 4: mm from the first corner at one scale.
    expected = (a.positions - a.first.corners[0]) / a.scale_px_per_mm
    np.testing.assert_allclose(a.strain.positions_mm, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"geometry": "affine"}, "geometry 'affine' is not one of scale, projective"),
        ({"lens_distortion": True}, "needs geometry 'projective'"),
        ({"lens_coefficients": (0.1, 0, 0, 0)}, "calibrated lens needs geometry 'projective'"),
        ({"geometry": "projective", "lens_coefficients": (0.1, 0)}, "4 finite numbers"),
        (
            {"geometry": "projective", "lens_distortion": True, "lens_coefficients": (0,) * 4},
            "not both",
        ),
    ],
)
def test_bad_geometry_parameters_are_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        Parameters(**kw)
