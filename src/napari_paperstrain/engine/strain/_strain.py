"""From dot positions to millimetres, displacements and strains (eqs. 1 and 4 to 8).

Grid indices follow the paper: ``k`` is the column (x, across the sample) and ``l`` the
row (y, the tensile direction). Arrays are indexed ``[frame, row, col]``. Strains are
fractions (0.01 is 1 %), engineering strains over a base of ``2 m`` pitches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "StrainResult",
    "displacements",
    "local_strains",
    "mean_strains",
    "scale_from_grid",
    "strain_tensor",
    "to_mm",
]


def scale_from_grid(positions: np.ndarray, pitch_mm: float) -> float:
    """Eq. 4's scale: RES in px/mm from the first frame's grid and the known pitch.

    The mean spacing of neighbouring nodes along rows and columns, over every valid pair,
    divided by the pitch.

    Parameters
    ----------
    positions : ndarray of shape (R, C, 2)
        The first frame's dot centres (row, col) px, NaN where missing.
    pitch_mm : float
        Printed grid pitch in mm.

    Returns
    -------
    float
        Pixels per mm of the sample.

    Raises
    ------
    ValueError
        If no two neighbouring nodes both have a dot.
    """
    d_col = np.linalg.norm(np.diff(positions, axis=1), axis=-1)
    d_row = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    spacing = np.concatenate([d_col[np.isfinite(d_col)], d_row[np.isfinite(d_row)]])
    if len(spacing) == 0:
        raise ValueError("no two neighbouring dots were found: cannot set the scale")
    return float(np.mean(spacing) / pitch_mm)


def to_mm(positions: np.ndarray, res_px_per_mm: float, origin: np.ndarray) -> np.ndarray:
    """Eqs. 1 and 4: pixel (row, col) to (y, x) in mm from ``origin`` (px).

    One isotropic scale: the sensor's pixels are square and the camera looks along the
    normal of the sample, as the paper assumes.

    Parameters
    ----------
    positions : ndarray of shape (..., 2)
        (row, col) px.
    res_px_per_mm : float
        The scale, px per mm of the sample.
    origin : ndarray of shape (2,)
        (row, col) px that becomes (0, 0) mm.

    Returns
    -------
    ndarray of shape (..., 2)
        (y, x) mm.
    """
    return (np.asarray(positions, dtype=float) - np.asarray(origin, dtype=float)) / res_px_per_mm


def displacements(positions_mm: np.ndarray) -> np.ndarray:
    """Eq. 5: displacement of every dot from the first frame, shape (F, R, C, 2) in mm.

    Parameters
    ----------
    positions_mm : ndarray of shape (F, R, C, 2)
        (y, x) of every dot in mm per frame.

    Returns
    -------
    ndarray of shape (F, R, C, 2)
        ``positions_mm - positions_mm[0]``; NaN where a dot is lost in either frame.
    """
    return positions_mm - positions_mm[0]


def _base_difference(a: np.ndarray, m: int, axis: int) -> np.ndarray:
    """``a[.., i + m, ..] - a[.., i - m, ..]`` along ``axis``, NaN within m of the edge."""
    out = np.full(a.shape, np.nan)
    n = a.shape[axis]
    if n > 2 * m:
        hi = np.take(a, np.arange(2 * m, n), axis=axis)
        lo = np.take(a, np.arange(0, n - 2 * m), axis=axis)
        index = [slice(None)] * a.ndim
        index[axis] = slice(m, n - m)
        out[tuple(index)] = hi - lo
    return out


def local_strains(positions_mm: np.ndarray, m: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 6 to 8: local relative deformations over a base of ``2 m`` pitches.

    Parameters
    ----------
    positions_mm : ndarray of shape (F, R, C, 2)
        (y, x) of every dot in mm; NaN where a dot was lost.
    m : int
        Half-base in pitches (the paper's base B = 4 mm is m = 2 at 1 mm pitch).

    Returns
    -------
    eps_x, eps_y : ndarray of shape (F, R, C)
        The relative change in length of the base joining the dots ``m`` before and
        ``m`` after each node, along its row of dots (``eps_x``) and along its column
        (``eps_y``); NaN at the edges (within ``m`` of the border) and where a dot of
        the pair is lost.

    Notes
    -----
    On a grid aligned with the image, stretched without turning, this is eq. 8 exactly:
    ``eps_x = (mx(k+m) - mx(k-m)) / Bx``. Eq. 8 takes the image x (or y) part of the
    base only, so on a grid at an angle t in the image a rotation r of the sample
    during the test would add about ``r tan t`` to every strain (0.5 deg on a 2 deg
    grid: nu 0.35 for 0.30), and any rotation leaves ``-r**2 / 2`` (-6e-4 at 2 deg, the
    rotation the paper reports in real tests). The base's length is free of both.
    """
    return _stretch(positions_mm, m, axis=2), _stretch(positions_mm, m, axis=1)


def _stretch(positions_mm: np.ndarray, m: int, axis: int) -> np.ndarray:
    """``|base(n)| / |base(first frame)| - 1`` of the bases along grid ``axis``.

    ``axis`` indexes ``positions_mm`` (F, R, C, 2): 2 differences between columns, along
    a row of dots (eps_x); 1 differences between rows, along a column of dots (eps_y).
    """
    length = np.linalg.norm(_base_difference(np.asarray(positions_mm, float), m, axis), axis=-1)
    return length / length[0] - 1.0


def strain_tensor(positions_mm: np.ndarray, m: int = 2) -> dict[str, np.ndarray]:
    """The in-plane small-strain tensor from the displacement gradient over ``2 m`` pitches.

    Beyond the paper, whose eq. 6 gives normal strains only. At each node the gradient
    ``G = [du_k du_l] [dX_k dX_l]^-1`` is solved from the displacement differences along
    the grid's two directions (base ``2 m``) and the same differences of the first-frame
    positions, so a grid at any angle or shear in the first frame is handled exactly. A
    turn r of the sample during the test leaves the small-strain tensor's ``-r**2 / 2`` in
    ``exx`` and ``eyy`` (-6e-4 at 2 deg), which :func:`local_strains` does not have.

    Parameters
    ----------
    positions_mm : ndarray of shape (F, R, C, 2)
        (y, x) of every dot in mm; NaN where a dot was lost.
    m : int
        Half-base in pitches: the differences span ``2 m`` pitches, centred on the node.

    Returns
    -------
    dict of ndarray (F, R, C)
        ``exx``, ``eyy``, ``exy`` (tensor shear, half the engineering shear),
        ``e1`` >= ``e2`` the principal strains, ``theta`` the angle of ``e1`` from the
        x axis towards y, in radians, and ``rotation`` the rigid rotation (radians).
        Each is NaN within ``m`` of any border of the grid and where a dot of either
        base is lost.
    """
    disp = displacements(positions_mm)
    # The same grid direction sits on different axes: disp[..., i] is (F, R, C), so k
    # (along a row, between columns) is axis 2 and l (between rows) axis 1; x0[..., i] is
    # (R, C), so k is axis 1 and l axis 0.
    du_k = np.stack([_base_difference(disp[..., i], m, axis=2) for i in (0, 1)], -1)
    du_l = np.stack([_base_difference(disp[..., i], m, axis=1) for i in (0, 1)], -1)
    x0 = positions_mm[0]
    dx_k = np.stack([_base_difference(x0[..., i], m, axis=1) for i in (0, 1)], -1)
    dx_l = np.stack([_base_difference(x0[..., i], m, axis=0) for i in (0, 1)], -1)
    # Columns are the two grid directions; rows the (y, x) components.
    du = np.stack([du_k, du_l], axis=-1)
    dxm = np.stack([dx_k, dx_l], axis=-1)
    det = dxm[..., 0, 0] * dxm[..., 1, 1] - dxm[..., 0, 1] * dxm[..., 1, 0]
    inv = np.empty_like(dxm)
    inv[..., 0, 0], inv[..., 1, 1] = dxm[..., 1, 1] / det, dxm[..., 0, 0] / det
    inv[..., 0, 1], inv[..., 1, 0] = -dxm[..., 0, 1] / det, -dxm[..., 1, 0] / det
    g = np.einsum("frcij,rcjk->frcik", du, inv)
    eyy, exx = g[..., 0, 0], g[..., 1, 1]
    exy = 0.5 * (g[..., 0, 1] + g[..., 1, 0])
    centre = 0.5 * (exx + eyy)
    radius = np.hypot(0.5 * (exx - eyy), exy)
    return {
        "exx": exx,
        "eyy": eyy,
        "exy": exy,
        "e1": centre + radius,
        "e2": centre - radius,
        "theta": 0.5 * np.arctan2(2 * exy, exx - eyy),
        "rotation": 0.5 * (g[..., 0, 1] - g[..., 1, 0]),
    }


def mean_strains(field: np.ndarray) -> np.ndarray:
    """Mean of a strain field over the valid nodes of each frame: S(n) (section 2.3).

    Parameters
    ----------
    field : ndarray of shape (F, R, C)
        A local strain field (eps_x, eps_y or a tensor component), NaN where undefined.

    Returns
    -------
    ndarray of shape (F,)
        The mean of each frame's finite values; NaN for a frame with none.
    """
    counts = np.isfinite(field).sum(axis=(1, 2))
    total = np.nansum(field, axis=(1, 2))
    return np.where(counts > 0, total / np.maximum(counts, 1), np.nan)


@dataclass(frozen=True)
class StrainResult:
    """Everything eqs. 1 to 8 give for one sequence.

    Attributes
    ----------
    positions_mm : ndarray of shape (F, R, C, 2)
        (y, x) of every dot in mm (eqs. 1, 4); NaN where invalid.
    displacement_mm : ndarray of shape (F, R, C, 2)
        Displacement of every dot from the first frame, mm (eq. 5).
    eps_x, eps_y : ndarray of shape (F, R, C)
        Local strains over a base of ``2 m`` pitches along the rows and the columns of dots
        (eqs. 6-8); NaN at the edges and where a dot of the base is lost.
    tensor : dict of str to ndarray (F, R, C)
        The small-strain tensor and its derived fields (:func:`strain_tensor`): ``exx``,
        ``eyy``, ``exy``, ``e1``, ``e2``, ``theta``, ``rotation``.
    mean_x, mean_y, mean_xy : ndarray of shape (F,)
        Sx, Sy and the mean tensor shear per frame (:func:`mean_strains`).
    """

    positions_mm: np.ndarray
    displacement_mm: np.ndarray
    eps_x: np.ndarray
    eps_y: np.ndarray
    tensor: dict[str, np.ndarray]
    mean_x: np.ndarray
    mean_y: np.ndarray
    mean_xy: np.ndarray

    @classmethod
    def compute(
        cls, positions_px: np.ndarray, res_px_per_mm: float, origin_px: np.ndarray, m: int = 2
    ) -> StrainResult:
        """Eqs. 1 to 8 on tracked pixel positions: every field of the result.

        Parameters
        ----------
        positions_px : ndarray of shape (F, R, C, 2)
            Dot centres (row, col) px of the full frame; NaN where a marker is invalid.
        res_px_per_mm : float
            The single scale (eqs. 1 and 4), px per mm of the sample.
        origin_px : ndarray of shape (2,)
            (row, col) px that becomes (0, 0) mm (the pipeline's top-left ROI corner).
        m : int
            Half-base in pitches (base ``2 m``).

        Returns
        -------
        StrainResult
            mm positions (:func:`to_mm`), displacements (:func:`displacements`),
            ``eps_x``/``eps_y`` (:func:`local_strains`), the tensor
            (:func:`strain_tensor`), and the means of ``eps_x``, ``eps_y`` and ``exy``
            per frame (:func:`mean_strains`).
        """
        pos_mm = to_mm(positions_px, res_px_per_mm, origin_px)
        eps_x, eps_y = local_strains(pos_mm, m)
        tensor = strain_tensor(pos_mm, m)
        return cls(
            pos_mm,
            displacements(pos_mm),
            eps_x,
            eps_y,
            tensor,
            mean_strains(eps_x),
            mean_strains(eps_y),
            mean_strains(tensor["exy"]),
        )
