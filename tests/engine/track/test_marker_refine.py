"""The tracked markers' final measurement (``Parameters.refine``): correlation, dots, paraboloid.

Scored on paper rendered by ``tests/_paper_render.py`` (independent of the engine) as
Table 1 does: the std over markers of the displacement error, mean over frames.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from _paper_render import Deformation, PaperScene, render, with_noise
from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.engine.detect import dot_kernel
from napari_paperstrain.engine.track import refine_paraboloid

SCENE = with_noise(PaperScene(n_rows=5, n_cols=6, res_px_per_mm=60.0, supersample=3, seed=21))


@pytest.fixture(scope="module")
def stretched():
    return render(SCENE, Deformation(stretch=0.04, poisson=0.3), n_frames=4)


def _std(a, seq):
    err = (a.positions - a.positions[0]) - (seq.truth - seq.truth[0])
    return float(np.nanstd(err[1:].reshape(len(err) - 1, -1, 2), axis=1).mean())


@pytest.fixture(scope="module")
def analyses(stretched):
    base = Parameters(res_px_per_mm=SCENE.res_px_per_mm, dot_mm=SCENE.dot_mm)
    return {
        refine: analyze(stretched.frames, stretched.corners, replace(base, refine=refine))
        for refine in ("correlation", "dots", "paraboloid")
    }


def test_correlation_is_the_default_and_beats_the_dots(stretched, analyses):
    assert Parameters().refine == "correlation"
    corr, dots = analyses["correlation"], analyses["dots"]
    assert corr.valid.all() and dots.valid.all()
    # Measured 0.0068 against 0.0099 px (4 % stretch, noise, fibres; the CRB is 0.0064).
    assert _std(corr, stretched) < 0.8 * _std(dots, stretched)
    # Frame 0 is the dots' in every mode: the same first frame.
    np.testing.assert_array_equal(corr.positions[0], dots.positions[0])


def test_correlation_records_zncc_and_sigma(analyses):
    a = analyses["correlation"]
    assert np.isnan(a.zncc[0]).all() and np.isnan(a.sigma_px[0]).all()
    # Measured: every marker correlated, ZNCC >= 0.995.
    assert np.isfinite(a.zncc[1:]).all() and (a.zncc[1:] > 0.98).all()
    # The noise gives a std near the measured error (median 0.0073 px; errors 0.0068).
    assert 0.005 < np.nanmedian(a.sigma_px[1:]) < 0.01
    assert np.isnan(analyses["dots"].zncc).all()


def test_paraboloid_is_the_papers_method(stretched, analyses):
    # The paraboloid on the filter's 3 x 3 maximum locks onto pixels: far worse than
    # the dot template (measured 0.037 px against 0.0099 px), yet a sub-pixel answer.
    p, dots = analyses["paraboloid"], analyses["dots"]
    assert p.valid.all()
    assert 2 * _std(dots, stretched) < _std(p, stretched) < 0.1
    assert not np.allclose(p.positions[1:], dots.positions[1:])


def test_paraboloid_vertex_of_a_smooth_peak():
    yy, xx = np.mgrid[0:40, 0:40].astype(float)
    truth = np.array([[20.3, 17.8], [12.6, 25.45]])
    image = np.ones((40, 40))
    for r, c in truth:
        image -= 0.8 * np.exp(-((yy - r) ** 2 + (xx - c) ** 2) / (2 * 2.5**2))
    found, ok = refine_paraboloid(image, np.rint(truth) + 0.4, dot_kernel(20.0, 0.3))
    assert ok.all()
    # Measured 0.037 / 0.048 px off: a 3 x 3 paraboloid's known bias, under 0.1 px.
    assert np.abs(found - truth).max() < 0.1


def test_refine_must_be_one_of_the_choices():
    with pytest.raises(ValueError, match="refine 'spline' is not one of correlation"):
        Parameters(refine="spline")
