"""Local strains at chosen nodes against the machine's force, on a generated known field.

The grid (9 x 11 nodes, 1 mm pitch) deforms by a displacement field whose local strains
are known in closed form at every node: ``u_y = a (A Y + B Y^2 + E X Y)`` and
``u_x = a (Cx X + D X Y)`` (mm, from node (0, 0)), with ``a`` rising linearly in image
time. Central differences over the strain base are exact for these polynomials, so
the tensor must give ``eyy = a (A + 2 B Y + E X)``, ``exx = a (Cx + D Y)`` and
``exy = a (E Y + D X) / 2`` to rounding, and eqs. 6 to 8 the change in length of the
bases, ``eps_x = |(1 + exx, a E Y)| - 1`` and ``eps_y = |(1 + eyy, a D X)| - 1``. The machine log's
force is ``K a`` at machine time = image time + DT, sampled every 10 ms.
"""

from __future__ import annotations

import numpy as np
import pytest

from napari_paperstrain.engine import LocalStrainError
from napari_paperstrain.engine.io import MachineLog
from napari_paperstrain.engine.rig import force_at
from napari_paperstrain.engine.strain import (
    COMPONENTS,
    NodeChoice,
    StrainResult,
    centre_node,
    local_curves,
    max_strain_node,
    strain_fields,
)

R, C, M = 9, 11, 2  # grid nodes, half-base in pitches
RES, ORIGIN = 20.0, np.array([40.0, 50.0])  # px/mm, px of node (0, 0)
A, B, E, CX, D = 0.004, 0.0004, 0.0002, -0.0012, -0.0001  # the field's coefficients
N_FRAMES, INTERVAL, DT, K = 12, 0.5, 1.37, 5000.0  # -, s, s, N per unit of a
TOL = 1e-12  # strain: rounding of px -> mm and of the differences


def _truth(a: np.ndarray, y: float, x: float) -> dict[str, np.ndarray]:
    eyy = a * (A + 2 * B * y + E * x)
    exx = a * (CX + D * y)
    # eps_x, eps_y: the bases' change in length, which their turn (E y, D x) lengthens
    # at second order.
    eps_x, eps_y = np.hypot(1 + exx, a * E * y) - 1, np.hypot(1 + eyy, a * D * x) - 1
    return {
        "eyy": eyy,
        "exx": exx,
        "exy": 0.5 * a * (E * y + D * x),
        "eps_y": eps_y,
        "eps_x": eps_x,
    }


@pytest.fixture(scope="module")
def field():
    """Strains of the known field, the image times, the amplitudes and the machine log."""
    t = np.arange(N_FRAMES) * INTERVAL
    a = t / t[-1]
    y, x = np.meshgrid(np.arange(R, dtype=float), np.arange(C, dtype=float), indexing="ij")
    uy = a[:, None, None] * (A * y + B * y**2 + E * x * y)
    ux = a[:, None, None] * (CX * x + D * x * y)
    pos_mm = np.stack([y + uy, x + ux], axis=-1)
    pos_px = ORIGIN + RES * pos_mm
    pos_px[7, 6, 10] = np.nan  # a dot lost: the base of node (6, 8) along the row in frame 7
    strain = StrainResult.compute(pos_px, RES, ORIGIN, M)
    mt = np.arange(0.0, t[-1] + DT + 2.0, 0.01)
    force = K * (mt - DT) / t[-1]
    log = MachineLog(time_s=mt, force_n=force, crosshead_mm=0.01 * force)
    return strain, t, a, log


def test_local_strain_at_nodes_against_force_equals_the_known_field(field):
    strain, t, a, log = field
    force = force_at(t, DT, log)
    np.testing.assert_allclose(force, K * a, rtol=0, atol=1e-9)  # linear: interpolated exactly
    fields = strain_fields(strain)
    # The centre of an odd grid is a node; eyy grows with Y and X: the most strained node
    # is the last one inside the base, in the last frame.
    assert centre_node(fields) == (4, 5)
    assert max_strain_node(fields) == (R - 1 - M, C - 1 - M) == (6, 8)
    assert max_strain_node(fields, frame=0) == (2, 2)  # all zero: the first defined node
    choices = [NodeChoice("centre"), NodeChoice("max"), NodeChoice.node(3, 7)]
    curves = local_curves(strain, choices, force)
    assert [(c.kind, c.first, c.last) for c in curves] == [
        ("centre", (4, 5), (4, 5)),
        ("max", (6, 8), (6, 8)),
        ("node", (3, 7), (3, 7)),
    ]
    assert [c.label for c in curves] == ["centre (4, 5)", "max (6, 8)", "node (3, 7)"]
    for curve in curves:
        assert curve.force_n is not None
        np.testing.assert_array_equal(curve.force_n, force)
        (r, c) = curve.first
        truth = _truth(a, float(r), float(c))
        lost = curve.first == (6, 8)
        for key in COMPONENTS:
            got = curve.strains[key].copy()
            if lost and key != "eps_y":  # only eq. 8's eps_y does not use the lost dot
                assert np.isnan(got[7]), key
                got[7] = truth[key][7]
            np.testing.assert_allclose(got, truth[key], rtol=0, atol=TOL, err_msg=key)
        np.testing.assert_array_equal(curve.valid_nodes, np.where(lost & (t == 3.5), 0, 1))
    # At the largest force the most strained node is ahead of the centre.
    assert curves[1].strains["eyy"][-1] == pytest.approx(A + 2 * B * 6 + E * 8, abs=TOL)
    assert curves[1].strains["eyy"][-1] > 1.25 * curves[0].strains["eyy"][-1]  # 1.27


def test_a_region_is_the_mean_over_its_nodes_and_edges_are_nan(field, tmp_path):
    strain, _, a, _ = field
    region = NodeChoice.region(5, 6, 3, 4)  # corners in either order
    assert (region.first, region.last) == ((3, 4), (5, 6))
    edge = NodeChoice.node(0, 0)  # within the base of the grid's edge: never defined
    got, corner = local_curves(strain, [region, edge])
    assert got.label == "nodes (3-5, 4-6)" and got.force_n is None
    # The local strains are linear in Y and X: their mean is the value at the centre (4, 5).
    mean_eyy = a * (A + 2 * B * 4.0 + E * 5.0)
    np.testing.assert_allclose(got.strains["eyy"], mean_eyy, rtol=0, atol=TOL)
    np.testing.assert_allclose(got.strains["exx"], a * (CX + D * 4.0), rtol=0, atol=TOL)
    np.testing.assert_array_equal(got.valid_nodes, np.full(N_FRAMES, 9))
    assert all(np.isnan(corner.strains[k]).all() for k in COMPONENTS)
    assert not corner.valid_nodes.any()
    # fields.npz holds the same fields: the same curves from the file.
    np.savez(tmp_path / "fields.npz", **strain_fields(strain))
    with np.load(tmp_path / "fields.npz") as saved:
        again = local_curves(saved, [region])[0]
    for key in COMPONENTS:
        np.testing.assert_array_equal(again.strains[key], got.strains[key])


def test_nodes_outside_the_grid_and_bad_inputs_are_one_line_errors(field):
    strain = field[0]
    with pytest.raises(LocalStrainError, match=r"node \(9, 0\) is outside the 9 x 11 grid"):
        local_curves(strain, [NodeChoice.node(9, 0)])
    with pytest.raises(LocalStrainError, match="3 forces for 12 frames"):
        local_curves(strain, force_n=np.zeros(3))
    with pytest.raises(LocalStrainError, match="without exy"):
        strain_fields({"exx": 0, "eyy": 0, "eps_x": 0, "eps_y": 0})
    tiny = StrainResult.compute(np.zeros((2, 4, 4, 2)), 1.0, np.zeros(2), M)
    with pytest.raises(LocalStrainError, match="no grid node has a local strain"):
        local_curves(tiny)
