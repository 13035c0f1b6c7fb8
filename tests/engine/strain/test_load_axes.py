"""A grid at an angle to the load: the angle reported, warned above 2 degrees, and the mean
strains offered on the load's axes."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import napari_paperstrain.cli._main as cli
from _frames import write_tiffs
from napari_paperstrain.engine import synth
from napari_paperstrain.engine.strain import (
    StrainResult,
    grid_load_angle,
    load_axes_strains,
    poisson_ratio,
)


def _stretched_grid(angle_deg: float, nu: float = 0.3) -> StrainResult:
    """A 15 x 15 grid at ``angle_deg`` in the image, stretched 0 to 4 % along image y."""
    r, c = np.mgrid[0:15, 0:15].astype(float) * 22.0
    t = np.radians(angle_deg)
    y0, x0 = r * np.cos(t) + c * np.sin(t), -r * np.sin(t) + c * np.cos(t)
    frames = [np.stack([y0 * (1 + e), x0 * (1 - nu * e)], -1) for e in np.linspace(0, 0.04, 6)]
    return StrainResult.compute(np.array(frames) + 200.0, 22.0, np.array([200.0, 200.0]), 2)


@pytest.mark.parametrize("angle", [0.0, 10.0, 30.0, 45.0])
def test_the_angle_is_found_and_the_load_axes_give_nu(angle):
    strain = _stretched_grid(angle)
    found = grid_load_angle(strain)
    # Exact geometry: the angle to 1e-6 deg, nu on the load's axes to 1e-3 (small-strain
    # tensor against the stretch of eq. 6: -1e-4 at 4 %).
    assert abs(abs(found.angle_deg) - angle) < 1e-6 and found.load_along == "y"
    on_grid = poisson_ratio(strain.mean_x, strain.mean_y)[-1]
    mean_x, mean_y = load_axes_strains(strain, found)
    assert poisson_ratio(mean_x, mean_y)[-1] == pytest.approx(0.3, abs=1e-3)
    if angle >= 10:
        assert abs(on_grid - 0.3) > 0.02  # the grid's lines give another nu (0.27 at 10)


def test_no_strain_gives_no_angle():
    strain = _stretched_grid(20.0, nu=0.3)
    still = replace(strain, tensor={k: v * 1e-3 for k, v in strain.tensor.items()})
    assert grid_load_angle(still) is None


@pytest.mark.slow
def test_a_grid_at_30_degrees_warns_and_strain_axes_load_measures_on_the_load(tmp_path, capsys):
    # Rendered independently of the strain code: a paper whose grid is turned 30 degrees,
    # pulled 0 to 3 % along the image's rows, nu 0.25.
    spec = synth.PaperSpec(shape=(420, 420), res_px_per_mm=22.0, n_rows=13, n_cols=13,
                           angle_deg=30.0, texture=0.02, noise_sigma=0.003, seed=3)  # fmt: skip
    seq = synth.make_sequence(spec, synth.motion_series("tensile", 4, 0.03), poisson=0.25)
    folder = write_tiffs(seq.frames, tmp_path / "frames")
    roi = ",".join(f"{v:.2f}" for v in np.asarray(seq.corners).ravel())
    base = ["analyze", str(folder), "--roi", roi, "--quiet", "--dot-mm", "0.25"]
    assert cli.main([*base, "--out", str(tmp_path / "grid")]) == 0
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if "principal stretch" in x]
    assert line.startswith("paperstrain analyze: warning: the grid lies at 30.")
    summary = json.loads((tmp_path / "grid" / "summary.json").read_text())
    assert abs(abs(summary["grid_load_angle_deg"]) - 30) < 0.5
    assert summary["strain_axes"] == "grid"
    assert cli.main([*base, "--out", str(tmp_path / "load"), "--strain-axes", "load"]) == 0
    load = json.loads((tmp_path / "load" / "summary.json").read_text())
    assert load["strain_axes"] == "load"
    # Measured: angle 29.997 deg; nu0 0.2492 on the load's axes, -0.092 on the grid's lines.
    assert load["poisson_fit"]["nu0"] == pytest.approx(0.25, abs=0.02)
    assert abs(summary["poisson_fit"]["nu0"] - 0.25) > 0.1
