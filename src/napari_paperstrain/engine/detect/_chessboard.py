"""Chessboard inner corners with sub-pixel precision: the reference plates' pattern.

Corners are saddle points of the Hessian of a Gaussian-smoothed image, linked into a lattice
along the board's edges. Sub-pixel refinement uses the point symmetry of a corner: a
homography keeps the two edges through it straight, so within the four squares around it
``I(c + d) = I(c - d)`` for any perspective, and a symmetric blur or pixel keeps it. ``c``
minimises ``sum_d w(d) (I(c + d) - I(c - d) - linear illumination terms)^2`` by Gauss-Newton
on a cubic B-spline of the image, with analytic derivatives: unlike a paraboloid fit there
is no pull towards the pixel grid. Coordinates are (row, col) px.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.draw import polygon

from napari_paperstrain.engine._errors import PlateError

__all__ = ["find_chessboard_corners", "refine_corners"]


def _bspline(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic B-spline weights of the 4 nodes around fractional ``t``, and their slopes."""
    s = 1.0 - t
    w = np.stack([s**3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3], -1)
    dw = np.stack([-0.5 * s**2, 1.5 * t**2 - 2 * t, -1.5 * t**2 + t + 0.5, 0.5 * t**2], -1)
    return w / 6.0, dw


class _Spline:
    """A cubic B-spline of the smoothed image: windows around points and their gradients."""

    PAD = 24

    def __init__(self, image: np.ndarray, smooth_px: float) -> None:
        img = np.asarray(image, dtype=float)
        self.smooth = ndimage.gaussian_filter(img, smooth_px, mode="nearest") if smooth_px else img
        coef = ndimage.spline_filter(self.smooth, order=3, mode="mirror")
        self.coef = np.pad(coef, self.PAD, mode="reflect")

    def windows(self, c: np.ndarray, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``I(c + d)`` and its gradient for integer ``d`` in ``[-h, h]^2``, each (K, n, n)."""
        n, fl = 2 * h + 1, np.floor(c).astype(int)
        wr, dwr = _bspline(c[:, 0] - fl[:, 0])
        wc, dwc = _bspline(c[:, 1] - fl[:, 1])
        base = np.clip(fl - h - 1 + self.PAD, 0, np.array(self.coef.shape) - n - 3)
        taps = np.arange(n + 3)
        g = self.coef[(base[:, 0, None] + taps)[:, :, None], (base[:, 1, None] + taps)[:, None]]
        a = sum(wr[:, i, None, None] * g[:, i : i + n] for i in range(4))
        da = sum(dwr[:, i, None, None] * g[:, i : i + n] for i in range(4))
        p = sum(wc[:, j, None, None] * a[:, :, j : j + n] for j in range(4))
        gr = sum(wc[:, j, None, None] * da[:, :, j : j + n] for j in range(4))
        return p, gr, sum(dwc[:, j, None, None] * a[:, :, j : j + n] for j in range(4))


@dataclass(frozen=True)
class _Refined:
    positions: np.ndarray
    ok: np.ndarray
    symmetry: np.ndarray  # 1 for a perfectly point-symmetric window
    turn: np.ndarray  # correlation with the window turned 90 degrees: near -1 at a corner
    contrast: np.ndarray


def _refine(
    spline: _Spline, start: ArrayLike, h: int, max_move: float, tol: float = 1e-5
) -> _Refined:
    """Gauss-Newton on the symmetry residual, for all points at once."""
    c = np.array(start, dtype=float).reshape(-1, 2)
    k, d = len(c), np.arange(-h, h + 1, dtype=float)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    w = np.exp(-(dr**2 + dc**2) / (0.5 * h**2)).ravel()
    # Linear illumination across the window, multiplicative and additive, (row, col) each:
    # a gradient is antisymmetric and would otherwise pull the centre.
    theta, r, done = np.zeros((k, 4)), np.zeros((k, w.size)), np.zeros(k, bool)
    for _ in range(40):
        act = np.flatnonzero(~done)
        if len(act) == 0:
            break
        p, gr, gc = spline.windows(c[act], h)
        pf, grf, gcf, th = p[:, ::-1, ::-1], gr[:, ::-1, ::-1], gc[:, ::-1, ::-1], theta[act]
        ad = th[:, 0, None, None] * dr + th[:, 1, None, None] * dc
        s, one = p + pf, np.ones_like(p)
        res = p - pf - ad * s - 2 * (th[:, 2, None, None] * dr + th[:, 3, None, None] * dc)
        cols = [gr - grf - ad * (gr + grf), gc - gcf - ad * (gc + gcf), -dr * s, -dc * s]
        jac = np.stack([*cols, -2 * dr * one, -2 * dc * one], 1).reshape(len(act), 6, -1)
        r[act] = res.reshape(len(act), -1)
        jtj = np.einsum("kpn,kqn,n->kpq", jac, jac, w)
        jtj += 1e-9 * np.trace(jtj, axis1=1, axis2=2)[:, None, None] * np.eye(6)
        rhs = np.einsum("kpn,kn,n->kp", jac, r[act], w)
        step = -np.linalg.solve(jtj, rhs[..., None])[..., 0]
        move = np.linalg.norm(step[:, :2], axis=1)
        step *= np.minimum(1.0, 0.5 / np.maximum(move, 1e-12))[:, None]  # trust region
        c[act] += step[:, :2]
        theta[act] += step[:, 2:]
        done[act] = move < tol
    p = spline.windows(c, h)[0].reshape(k, -1)
    z = p - (p @ w / w.sum())[:, None]
    var = np.maximum((z**2) @ w, 1e-30)
    zt = np.rot90(z.reshape(k, 2 * h + 1, 2 * h + 1), axes=(1, 2)).reshape(k, -1)
    ok = done & (np.linalg.norm(c - np.reshape(start, (-1, 2)), axis=1) <= max_move)
    sym = 1 - ((r**2) @ w) / (2 * var)
    return _Refined(c, ok, sym, ((z * zt) @ w) / var, 2 * np.sqrt(var / w.sum()))


def _half_window(grid: np.ndarray) -> np.ndarray:
    """Window half-size per corner: 0.45 of its nearest neighbour's distance, 3 to 15 px."""
    flat = grid.reshape(-1, 2)
    good = np.isfinite(flat).all(axis=1)
    side = np.full(len(flat), 7.0)
    if good.sum() > 1:
        side[good] = cKDTree(flat[good]).query(flat[good], k=2)[0][:, 1]
    return np.clip(np.floor(0.45 * side), 3, 15).astype(int).reshape(grid.shape[:2])


def refine_corners(
    image: np.ndarray,
    corners: np.ndarray,
    half_window: float | None = None,
    smooth_px: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel chessboard corners from approximate ``corners`` (R, C, 2) (row, col).

    Each must lie within half a window of its corner; ``half_window`` (px) defaults to 0.45
    of the local square side. Returns the refined (R, C, 2) corners, NaN where refinement
    failed or found no chessboard corner, and ``ok`` (R, C).

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey frame.
    corners : ndarray of shape (R, C, 2)
        Approximate corners (row, col) px; NaN ones are skipped.
    half_window : float, optional
        Half the refinement window, px.
    smooth_px : float, optional
        Scale (px) of the spline smoothing the image.

    Returns
    -------
    corners : ndarray of shape (R, C, 2)
        The refined corners; NaN where refinement failed.
    ok : ndarray of shape (R, C), bool
        Where a chessboard corner was found.
    """
    grid = np.asarray(corners, dtype=float)
    half = _half_window(grid) if half_window is None else np.full(grid.shape[:2], half_window)
    good = np.isfinite(grid).all(axis=-1)
    lo = np.maximum(np.floor(np.nanmin(grid[good], axis=0)).astype(int) - 40, 0)
    hi = np.ceil(np.nanmax(grid[good], axis=0)).astype(int) + 40
    spline = _Spline(np.asarray(image)[lo[0] : hi[0], lo[1] : hi[1]], smooth_px)
    out, ok = np.full(grid.shape, np.nan), np.zeros(grid.shape[:2], bool)
    for h in np.unique(half[good]):
        sel = good & (half == h)
        res = _refine(spline, grid[sel] - lo, int(h), 0.5 * h)
        sel_ok = res.ok & (res.symmetry > 0.5) & (res.turn < -0.2)
        out[sel] = np.where(sel_ok[:, None], res.positions + lo, np.nan)
        ok[sel] = sel_ok
    return out, ok


def _region_mask(shape: tuple[int, int], region: ArrayLike | None) -> np.ndarray:
    """Mask of ``region``: None, a bbox (r0, c0, r1, c1) or a (4, 2) quadrilateral."""
    if region is None:
        return np.ones(shape, bool)
    reg = np.asarray(region, dtype=float)
    if reg.shape == (4,):
        reg = reg[[0, 1, 0, 3, 2, 3, 2, 1]].reshape(4, 2)
    if reg.shape != (4, 2):
        raise ValueError(f"a plate region is (4, 2) vertices or (r0, c0, r1, c1), not {reg.shape}")
    mask = np.zeros(shape, bool)
    mask[polygon(reg[:, 0], reg[:, 1], shape)] = True
    if not mask.any():
        raise PlateError("the plate region lies outside the image")
    return mask


def _saddles(smooth: np.ndarray, mask: np.ndarray, sigma: float, n_min: int) -> np.ndarray:
    """Integer positions of strong saddle points (negative Hessian determinant)."""
    h = [ndimage.gaussian_filter(smooth, sigma, order=o) for o in ((2, 0), (0, 2), (1, 1))]
    saddle = np.where(mask, h[2] ** 2 - h[0] * h[1], 0.0)
    peak = (saddle == ndimage.maximum_filter(saddle, size=5)) & (saddle > 0)
    peak[:3], peak[-3:], peak[:, :3], peak[:, -3:] = False, False, False, False
    peaks = np.argwhere(peak)
    values = saddle[tuple(peaks.T)]
    if len(peaks) == 0:
        return peaks
    # Board corners are the strongest saddles; the n_min-th strongest sets the scale of
    # "strong", robust to a few brighter stray ones (a glint, a cable across an edge).
    return peaks[values > 0.04 * np.sort(values)[::-1][min(n_min, len(values)) - 1]]


def _edge_links(smooth: np.ndarray, pts: np.ndarray, contrast: np.ndarray) -> list[list[int]]:
    """For each corner, the corners it shares a board edge with.

    The squares on the two sides of an edge between neighbouring corners have opposite
    colours all along it; across a square's diagonal, or two edges, they do not.
    """
    dist, idx = cKDTree(pts).query(pts, k=min(9, len(pts)))
    i = np.repeat(np.arange(len(pts)), idx.shape[1] - 1)
    j = idx[:, 1:].ravel()
    keep = np.isfinite(dist[:, 1:].ravel()) & (dist[:, 1:].ravel() > 3)
    i, j = i[keep], j[keep]
    v = pts[j] - pts[i]
    normal = 0.25 * np.stack([-v[:, 1], v[:, 0]], -1)[:, None]
    mid = pts[i][:, None] + np.linspace(0.3, 0.7, 5)[None, :, None] * v[:, None]
    diff = ndimage.map_coordinates(smooth, (mid + normal).reshape(-1, 2).T, order=1)
    diff -= ndimage.map_coordinates(smooth, (mid - normal).reshape(-1, 2).T, order=1)
    diff = diff.reshape(len(i), -1) / (0.3 * np.minimum(contrast[i], contrast[j]))[:, None]
    edge = np.all(diff > 1, axis=1) | np.all(diff < -1, axis=1)
    pairs = set(zip(i[edge].tolist(), j[edge].tolist(), strict=True))
    links: list[list[int]] = [[] for _ in pts]
    for a, b in pairs:
        if (b, a) in pairs:  # both ends agree
            links[a].append(b)
    return links


def _lattices(pts: np.ndarray, links: list[list[int]]) -> list[np.ndarray]:
    """Each connected lattice as an (R, C, 2) grid (NaN where empty), by breadth-first growth."""
    grids, seen = [], np.zeros(len(pts), bool)
    for seed in np.argsort([-len(li) for li in links]):
        if seen[seed] or not links[seed]:
            continue
        u = pts[links[seed][0]] - pts[seed]
        basis = {seed: (np.array([-u[1], u[0]]), u)}  # (row step, col step)
        labels, taken, queue = {seed: (0, 0)}, {(0, 0)}, [seed]
        while queue:
            a = queue.pop(0)
            vr, vc = basis[a]
            steps = {(1, 0): vr, (-1, 0): -vr, (0, 1): vc, (0, -1): -vc}
            for b in links[a]:
                d = pts[b] - pts[a]
                cos = {s: d @ v / np.linalg.norm(d) / np.linalg.norm(v) for s, v in steps.items()}
                s = max(cos, key=cos.get)
                ratio = np.linalg.norm(d) / np.linalg.norm(steps[s])
                target = (labels[a][0] + s[0], labels[a][1] + s[1])
                if cos[s] < 0.7 or not 0.6 < ratio < 1.6 or b in labels or target in taken:
                    continue
                labels[b] = target
                taken.add(target)
                # The new corner's steps: this link along its own direction, else inherited.
                basis[b] = (d * s[0] if s[0] else vr, d * s[1] if s[1] else vc)
                queue.append(b)
        seen[list(labels)] = True
        if len(labels) >= 4:
            ij = np.array(list(labels.values()))
            ij -= ij.min(axis=0)
            grid = np.full((*(ij.max(axis=0) + 1), 2), np.nan)
            grid[ij[:, 0], ij[:, 1]] = pts[list(labels)]
            grids.append(_trim(grid))
    return grids


def _trim(grid: np.ndarray) -> np.ndarray:
    """Drop the emptiest border row or column until the lattice is complete."""
    while grid.size and np.isnan(grid).any():
        miss = np.isnan(grid[..., 0])
        fr = [miss[0].mean(), miss[-1].mean(), miss[:, 0].mean(), miss[:, -1].mean()]
        cut = [np.s_[1:], np.s_[:-1], np.s_[:, 1:], np.s_[:, :-1]][int(np.argmax(fr))]
        grid = grid[cut]
    return grid


def _canonical(grid: np.ndarray, pattern: tuple[int, int] | None) -> np.ndarray | None:
    """Rows downwards and columns rightwards, as far as the board's rotation allows.

    Of the labellings that are right-handed like the image's own (and have ``pattern``'s
    shape when given), the one turned least from the image axes.
    """
    best, best_angle = None, np.inf
    for g in (grid, grid.transpose(1, 0, 2)):
        for h in (g, g[::-1], g[:, ::-1], g[::-1, ::-1]):
            if pattern is not None and h.shape[:2] != tuple(pattern):
                continue
            vr = np.mean(np.diff(h, axis=0), axis=(0, 1))
            vc = np.mean(np.diff(h, axis=1), axis=(0, 1))
            angle = abs(np.arctan2(vr[1], vr[0])) + abs(np.arctan2(-vc[0], vc[1]))
            if vr[0] * vc[1] - vr[1] * vc[0] > 0 and angle < best_angle - 1e-9:
                best, best_angle = h, angle
    return best


def find_chessboard_corners(
    image: np.ndarray,
    region: ArrayLike | None = None,
    pattern: tuple[int, int] | None = None,
    *,
    sigma: float = 1.5,
) -> np.ndarray:
    """Sub-pixel inner corners of a chessboard, as an (n_rows, n_cols, 2) (row, col) grid.

    Parameters
    ----------
    image : ndarray (M, N)
        Grey frame.
    region : array-like, optional
        The plate: (4, 2) (row, col) vertices or a bbox (r0, c0, r1, c1); whole image if None.
    pattern : (int, int), optional
        Inner corners (n_rows, n_cols); a board turned a quarter turn is re-indexed to this
        shape. When omitted, the largest complete lattice in the region is returned.
    sigma : float
        Scale (px) of the saddle detector; squares should be larger than about 4 sigma.

    Returns
    -------
    corners : ndarray (n_rows, n_cols, 2)
        Row 0 at the top and column 0 at the left of the image as far as the board's
        rotation allows (the right-handed labelling turned least from the image axes).

    Raises
    ------
    PlateError
        No board, or not all of ``pattern``'s corners, was found.
    """
    img = np.asarray(image, dtype=float)
    if img.ndim != 2:
        raise ValueError(f"a grey (M, N) image is needed, got shape {img.shape}")
    mask = _region_mask(img.shape, region)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    lo = np.maximum([rows[0] - 30, cols[0] - 30], 0)
    box = np.s_[lo[0] : rows[-1] + 31, lo[1] : cols[-1] + 31]
    spline = _Spline(img[box], 1.0)
    n_min = max(int(np.prod(pattern)) // 2 if pattern is not None else 6, 4)
    want = f"{pattern[0]}x{pattern[1]} " if pattern is not None else ""
    saddles = _saddles(spline.smooth, mask[box], sigma, n_min)
    if len(saddles) < 4:  # a blank or uniform region: no corner to refine
        raise PlateError(f"no {want}chessboard found in the plate region; check the region")
    found = _refine(spline, saddles, 4, 2.0, tol=1e-3)
    keep = found.ok & (found.symmetry > 0.6) & (found.turn < -0.2)
    order = np.argsort(-found.symmetry[keep])
    pts, contrast = found.positions[keep][order], found.contrast[keep][order]
    drop = np.zeros(len(pts), bool)
    for a, b in sorted(cKDTree(pts).query_pairs(1.5)) if len(pts) else ():
        drop[b] |= not drop[a]  # saddle peaks of one corner converge together
    pts, contrast = pts[~drop], contrast[~drop]
    grids = _lattices(pts, _edge_links(spline.smooth, pts, contrast)) if len(pts) > 1 else []
    fits = [g for g in grids if min(g.shape[:2]) >= 2]
    if pattern is not None:
        fits = [g for g in fits if sorted(g.shape[:2]) == sorted(pattern)]
    if not fits:
        big = max(grids, key=np.size, default=np.zeros((0, 0, 2)))
        if min(big.shape[:2]) < 2:
            raise PlateError(f"no {want}chessboard found in the plate region")
        raise PlateError(
            f"incomplete chessboard: {big.shape[0]}x{big.shape[1]} inner corners "
            f"found, {want}expected"
        )
    grid = _canonical(max(fits, key=np.size), pattern) + lo
    refined, ok = refine_corners(img, grid)
    return np.where(ok[..., None], refined, grid)
