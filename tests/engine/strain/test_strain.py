"""Eqs. 1 and 4 to 9 on exact positions: affine motions give exact strains."""

import numpy as np
import pytest

from napari_paperstrain.engine.strain import (
    fit_poisson,
    fit_warning,
    jaw_slip,
    local_strains,
    mean_strains,
    poisson_ratio,
    scale_from_grid,
    strain_profiles,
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


def _rotation(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _eq8(pos, m=2):
    """Eq. 8 as the paper writes it: the image x (y) part of the base only."""
    d = pos - pos[0]
    ex = (d[:, :, 2 * m :, 1] - d[:, :, : -2 * m, 1]) / (
        pos[0, :, 2 * m :, 1] - pos[0, :, : -2 * m, 1]
    )
    ey = (d[:, 2 * m :, :, 0] - d[:, : -2 * m, :, 0]) / (
        pos[0, 2 * m :, :, 0] - pos[0, : -2 * m, :, 0]
    )
    return ex, ey


def test_a_grid_tilted_in_the_image_turning_in_the_test_keeps_its_strains():
    # The grid at 2 deg in the image; the sample turns 0.5 deg while it is stretched 1 %
    # along the grid's columns with nu = 0.3: the rotation must not enter the strains.
    g = _move(_grid(11, 9), _rotation(2.0))
    stretch = _rotation(2.0) @ np.diag([1.01, 1 - 0.3 * 0.01]) @ _rotation(-2.0)
    pos = np.stack([g, _move(g, _rotation(0.5) @ stretch, (0.3, -0.2))])
    ex, ey = local_strains(pos, m=2)
    sx, sy = np.nanmean(ex[1]), np.nanmean(ey[1])
    assert abs(sy - 0.01) < 1e-12 and abs(sx + 0.003) < 1e-12
    assert abs(-sx / sy - 0.3) < 1e-10
    # Eq. 8's image-axis parts: off by about 0.5 deg x tan(2 deg) in each strain.
    paper_x, paper_y = (np.nanmean(e[1]) for e in _eq8(pos))
    assert abs(-paper_x / paper_y - 0.3) > 0.04


def test_rigid_rotation_gives_no_local_strain_and_eq8_on_an_aligned_grid():
    g = _grid()
    turned = np.stack([g, _move(g, _rotation(2.0), (1.0, 2.0))])
    ex, ey = local_strains(turned, m=2)
    assert np.nanmax(np.abs([ex[1], ey[1]])) < 1e-12
    # Eq. 8's x part leaves cos(2 deg) - 1 = -6.1e-4 in both.
    assert np.nanmax(_eq8(turned)[0][1]) < -6e-4
    # Grid aligned, stretched along its axes: the length is eq. 8's x (y) part.
    rng = np.random.default_rng(5)
    stretched = np.stack([g, _move(g, np.diag([1.02, 0.994]), (0.4, 0.1))])
    stretched[1] += rng.normal(0, 1e-4, stretched[1].shape) * [0, 1]  # along x only
    ex, ey = local_strains(stretched, m=2)
    paper_x, paper_y = _eq8(stretched)
    np.testing.assert_allclose(ex[1][:, 2:-2], paper_x[1], atol=1e-12)
    # Across the base the noise enters the length at second order only: (1e-4)**2 / 4.
    np.testing.assert_allclose(ey[1][2:-2], paper_y[1], rtol=0, atol=1e-8)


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
    assert fit.r_squared == pytest.approx(1.0, abs=1e-12) and fit.intercept_stderr < 1e-9


def test_poisson_fit_quality_matches_numpy_polyfit():
    # nu = 0.3 - 2 Sy plus seeded noise: R^2 and the intercept's standard error as
    # numpy's independent least squares gives them.
    sy = np.linspace(0.0, 0.04, 31)
    nu = 0.3 - 2.0 * sy + np.random.default_rng(7).normal(0, 0.01, sy.size)
    fit = fit_poisson(sy, nu, 0.3)
    x, y = sy[fit.frames], nu[fit.frames]
    coef, cov = np.polyfit(x, y, 1, cov="unscaled")
    resid = y - np.polyval(coef, x)
    stderr = np.sqrt(cov[1, 1] * np.sum(resid**2) / (len(x) - 2))
    r2 = 1 - np.sum(resid**2) / np.sum((y - y.mean()) ** 2)
    assert fit.intercept == pytest.approx(coef[1], rel=1e-9)
    assert fit.intercept_stderr == pytest.approx(stderr, rel=1e-6)
    assert fit.r_squared == pytest.approx(r2, rel=1e-9) and 0 < fit.r_squared < 1


def test_strain_profiles_are_row_means_at_their_distance_from_the_bottom_row():
    # Frame 1 stretched 3 % along y: distances stay those of frame 0 (the bottom row at
    # 0, the top at (R - 1) pitches), each row's profile is the mean of its strains.
    g = _grid(n_rows=9, n_cols=7)
    positions = np.stack([g, _move(g, [[1.03, 0], [0, 1.0]])])
    field = np.zeros((2, 9, 7))
    field[1] = 0.03
    field[1, 4, :3] = np.nan  # a row half without values still has a mean
    field[1, 6] = np.nan  # one without any has none
    field[1, 2, 0] = 0.05
    distance, profile = strain_profiles(field, positions)
    np.testing.assert_allclose(distance, 8.0 - np.arange(9), rtol=0, atol=1e-12)
    np.testing.assert_allclose(profile[0], 0.0, atol=0)
    assert np.isnan(profile[1, 6]) and profile[1, 4] == pytest.approx(0.03, abs=1e-15)
    assert profile[1, 2] == pytest.approx((0.05 + 6 * 0.03) / 7, abs=1e-15)


def test_a_frame_without_any_strain_has_no_mean_strain():
    field = np.full((3, 4, 5), 0.01)
    field[1] = np.nan
    np.testing.assert_array_equal(np.isnan(mean_strains(field)), [False, True, False])


def test_a_rigid_motion_gives_no_poisson_fit_and_says_why():
    # A translation keeps every base's length: Sy is 0 or a rounding residue, as the
    # tracker gave it on a grid of a whole number of px per pitch. The fit raised
    # LinAlgError there, after the whole sequence was tracked.
    tiny = 5.551115123125783e-17
    sy = np.array([0, 0, tiny, 0, 0, tiny, tiny, tiny, 0])
    nu = np.array([np.nan, np.nan, 1.714, np.nan, np.nan, -1.143, -3.0, 3.429, np.nan])
    fit = fit_poisson(sy, nu, 0.3)
    assert np.isnan(fit.intercept) and np.isnan(fit.slope) and len(fit.frames) == 0
    assert fit_warning(sy, fit, 0.3).startswith("no frame has a mean strain Sy")
    # Frames of one and the same strain: no line either, and no raise.
    same = fit_poisson(np.full(5, 0.01), np.full(5, 0.3), 0.3)
    assert np.isnan(same.intercept) and len(same.frames) == 5
    # A real but small test (microstrains) is still fitted.
    sy = np.linspace(0, 2e-5, 11)
    small = fit_poisson(sy, np.full(11, 0.3), 0.3)
    assert small.intercept == pytest.approx(0.3, abs=1e-9) and len(small.frames) == 8


def test_jaw_slip_is_the_mean_of_the_bottom_row_and_ignores_a_loss_while_turning():
    disp = np.zeros((4, 4, 5, 2))
    disp[2, -1, :, 0] = [0.1, 0.1, 0.2, 0.2, 0.1]
    # Frame 3: the row slid 0.05 mm and turned (1e-3 mm per column); two markers lost.
    disp[3, -1, :, 0] = 0.05 + 1e-3 * (np.arange(5) - 2.0)
    disp[3, -1, [3, 4], 0] = 9.0  # what a lost marker may hold: never read
    valid = np.ones((4, 4, 5), bool)
    valid[1, -1, :] = False  # the whole row lost: no slip
    valid[3, -1, [3, 4]] = False
    slip = jaw_slip(disp, valid)
    assert slip[0] == 0 and np.isnan(slip[1])
    np.testing.assert_allclose(slip[2:], [0.14, 0.05], rtol=0, atol=1e-15)
    # The plain mean of the valid markers would read 0.049 in frame 3.
    assert abs(np.mean(disp[3, -1, :3, 0]) - 0.049) < 1e-12


def test_a_fit_resting_on_few_frames_is_named_with_the_frame_that_set_the_peak():
    sy = np.linspace(0, 0.02, 30)
    nu = np.full(30, 0.3)
    nu[0] = np.nan
    fit = fit_poisson(sy, nu, 0.3)
    assert abs(fit.intercept - 0.3) < 1e-12 and fit_warning(sy, fit, 0.3) is None
    glitch = sy.copy()
    glitch[17] = 0.08  # one frame far above the others
    fit = fit_poisson(glitch, nu, 0.3)
    assert np.isnan(fit.intercept) and list(fit.frames) == [17]
    note = fit_warning(glitch, fit, 0.3)
    assert note.startswith("the Poisson fit rests on 1 frame: only they reach 0.3 x")
    assert "(0.08, at frame 17)" in note
    flat = np.zeros(5)
    assert fit_warning(flat, fit_poisson(flat, np.full(5, np.nan)), 0.3) == (
        "no frame has a mean strain Sy: the Poisson fit needs 3 or more"
    )
    two = np.array([0.0, 0.01])
    assert fit_warning(two, fit_poisson(two, np.array([np.nan, 0.3])), 0.3).startswith(
        "only 1 frame has a mean strain Sy"
    )
