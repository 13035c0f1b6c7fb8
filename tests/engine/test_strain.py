"""Eqs. 1 and 4 to 9 on exact positions: affine motions give exact strains."""

import numpy as np

from napari_paperstrain.engine.poisson import fit_poisson, jaw_slip, poisson_ratio
from napari_paperstrain.engine.strain import (
    local_strains,
    scale_from_grid,
    strain_tensor,
    to_mm,
)


def _grid(n_rows=9, n_cols=7, pitch=1.0):
    rr, cc = np.mgrid[0:n_rows, 0:n_cols] * pitch
    return np.stack([rr, cc], -1).astype(float)


def _move(g, matrix, offset=(0.0, 0.0)):
    return g @ np.asarray(matrix).T + np.asarray(offset)


def test_uniaxial_stretch_gives_exact_local_strains():
    g = _grid()
    pos = np.stack([g, _move(g, [[1.03, 0], [0, 1 - 0.3 * 0.03]], (0.2, -0.1))])
    ex, ey = local_strains(pos, m=2)
    inner = np.s_[1, 2:-2, 2:-2]
    np.testing.assert_allclose(ey[1, 2:-2, :], 0.03, atol=1e-12)
    np.testing.assert_allclose(ex[1, :, 2:-2], -0.009, atol=1e-12)
    assert np.isnan(ey[1, :2]).all() and np.isnan(ex[1, :, -2:]).all()
    t = strain_tensor(pos, m=2)
    np.testing.assert_allclose(t["eyy"][inner], 0.03, atol=1e-12)
    np.testing.assert_allclose(t["exx"][inner], -0.009, atol=1e-12)
    np.testing.assert_allclose(t["exy"][inner], 0.0, atol=1e-12)
    np.testing.assert_allclose(t["e1"][inner], 0.03, atol=1e-12)


def test_rigid_rotation_gives_no_strain_tensor():
    a = np.deg2rad(0.5)
    rot = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    g = _grid()
    t = strain_tensor(np.stack([g, _move(g, rot)]), m=1)
    # Small-strain tensor of a rotation is second order in the angle.
    assert np.nanmax(np.abs([t["exx"][1], t["eyy"][1], t["exy"][1]])) < a**2
    np.testing.assert_allclose(t["rotation"][1, 1:-1, 1:-1], -a, rtol=1e-3)


def test_simple_shear_tensor_shear_is_half_the_engineering_shear():
    g = _grid()
    t = strain_tensor(np.stack([g, _move(g, [[1, 0], [0.02, 1]])]), m=2)
    np.testing.assert_allclose(t["exy"][1, 2:-2, 2:-2], 0.01, atol=1e-12)


def test_scale_and_mm():
    g = _grid(pitch=23.7)
    assert abs(scale_from_grid(g, 1.0) - 23.7) < 1e-12
    np.testing.assert_allclose(to_mm(g, 23.7, g[0, 0])[-1, -1], [8.0, 6.0])


def test_poisson_ratio_fit_recovers_a_linear_law():
    sy = np.linspace(0, 0.04, 21)
    nu_true = 0.3 - 2.0 * sy
    sx = -nu_true * sy
    nu = poisson_ratio(sx, sy)
    assert np.isnan(nu[0])
    fit = fit_poisson(sy, nu, 0.3)
    assert fit.frames[0] == np.argmax(sy >= 0.3 * 0.04)
    assert abs(fit.intercept - 0.3) < 1e-12 and abs(fit.slope + 2.0) < 1e-9


def test_jaw_slip_is_the_mean_of_the_bottom_row():
    disp = np.zeros((3, 4, 5, 2))
    disp[2, -1, :, 0] = [0.1, 0.1, 0.2, 0.2, 9.0]
    valid = np.ones((3, 4, 5), bool)
    valid[2, -1, -1] = False
    np.testing.assert_allclose(jaw_slip(disp, valid), [0, 0, 0.15])
