"""A sequence with no strain gets no Poisson fit, and one line saying why."""

import re
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.engine.io import analysis_warnings, read_frame
from napari_paperstrain.engine.strain import fit_poisson, fit_warning, mean_strain_noise

GRIDS = Path("dot_grids") / "circles_7x7_webcam"


def test_mean_strain_noise_is_the_standard_error_of_the_frame_mean():
    rng = np.random.default_rng(3)
    field = rng.normal(0.01, 2e-4, (4, 30, 20))
    field[1, :5] = np.nan  # nodes without a strain do not count
    noise = mean_strain_noise(field)
    # 600 (500) values of sd 2e-4: about 8.2e-6 (8.9e-6); the sample sd is within 10 %.
    np.testing.assert_allclose(noise[[0, 2, 3]], 2e-4 / np.sqrt(600), rtol=0.1)
    assert noise[1] == np.nanstd(field[1], ddof=1) / np.sqrt(500)
    assert np.isnan(mean_strain_noise(np.full((1, 3, 3), np.nan))[0])


def test_strains_inside_the_noise_are_not_fitted():
    sy = np.array([0.0, 1.0e-9, 1.1e-9, 1.2e-9, 1.3e-9])
    nu = np.array([np.nan, 6.0, 6.01, 6.02, 6.03])  # a clean line through noise
    noise = np.full(5, 1e-9)
    assert np.isfinite(fit_poisson(sy, nu, 0.3).intercept)  # without the noise: a "fit"
    fit = fit_poisson(sy, nu, 0.3, noise=noise)
    assert np.isnan(fit.intercept) and len(fit.frames) == 0
    assert fit.sy_resolved == 1e-8  # 10 standard errors at the peak frame
    assert fit_warning(sy, fit, 0.3) == (
        "no Poisson fit: the largest mean strain |Sy| 1.3e-09 is below the 1e-08 the "
        "markers' scatter resolves; the frames show no strain"
    )
    # Real strains, 1000 times the noise: fitted as before.
    fit = fit_poisson(sy * 1e7, nu, 0.3, noise=noise)
    assert np.isfinite(fit.intercept) and list(fit.frames) == [1, 2, 3, 4]


def test_five_copies_of_one_photograph_give_no_fit(shared_data):
    """A real webcam photo of a dot grid, five times: Sy is a 2e-10 residue of tracking."""
    grids = shared_data / GRIDS
    image = read_frame(grids / "circles1.png")
    text = (grids / "circles_corners1.dat").read_text()
    numbers = [float(v) for v in re.findall(r"[-+]?\d+\.\d+e[-+]\d+", text.split("data:")[1])]
    ref = np.array(numbers).reshape(7, 7, 2)[..., ::-1]
    corners = np.array([ref[0, 0], ref[0, -1], ref[-1, -1], ref[-1, 0]])
    a = analyze([image] * 5, corners, Parameters(base_m=1))
    # Measured: |Sy| 2.1e-10, resolvable from 4.2e-08.
    assert np.nanmax(np.abs(a.strain.mean_y)) < 1e-8
    assert np.isnan(a.fit.intercept)
    notes = [n for n in analysis_warnings(a) if n.startswith("no Poisson fit")]
    assert len(notes) == 1 and "the frames show no strain" in notes[0]
