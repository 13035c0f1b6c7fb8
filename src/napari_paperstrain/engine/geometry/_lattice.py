"""Finding the printed grid with no corners given: dots linked into a lattice.

A photograph holds more than the grid (the jaws, a hand, a sweater, the sample's edge),
and a tilted or distorted view has no single pitch, so the grid is found from the dots
themselves rather than from one spectral peak:

1. pitch and dot size come from :mod:`.detect`; when the spectrum of the whole view
   is too smeared by perspective (or too cluttered) for that, a few dot sizes on a
   geometric ladder are tried instead, and the hypothesis whose lattice is largest and
   darkest wins;
2. the maxima of the eq. 3 dot filter (:mod:`.detect`) are the candidate dots;
3. a seed dot whose four nearest neighbours form two opposite pairs fixes the two
   lattice directions; the lattice then grows node by node, each new node predicted by
   the affine map of the nodes already linked within two steps of it (which follows
   perspective and lens distortion, unlike one global pair of lattice vectors), and
   taking the nearest dot within 0.3 of the local step whose contrast is at least half
   the grid's;
4. the largest rectangle of lattice nodes that are all present is the proposed grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from napari_paperstrain.engine.detect import (
    dot_kernel,
    estimate_dot_diameter,
    estimate_pitch,
    filter_dots,
    refine_subpixel,
)
from napari_paperstrain.engine.grid import order_corners

__all__ = ["FoundGrid", "find_grid", "propose_roi"]

# Working size for the search: a 26-megapixel frame is searched at ~1/5 scale and the
# corners refined at full scale.
_MAX_SIDE = 1400


@dataclass(frozen=True)
class FoundGrid:
    """The complete grid rectangle found in an image.

    Attributes
    ----------
    positions : ndarray (R, C, 2)
        Dot centres (row, col) px, every node present.
    corners : ndarray (4, 2)
        Its corner dots ordered top-left, top-right, bottom-right, bottom-left.
    pitch_px, dot_px : float
        Median step between linked dots and the dot diameter used for detection.
    """

    positions: np.ndarray
    corners: np.ndarray
    pitch_px: float
    dot_px: float


def _seeds(pos: np.ndarray, strength: np.ndarray, limit: int) -> list[tuple[int, np.ndarray]]:
    """Dots whose 4 nearest neighbours are two opposite pairs, strongest first."""
    if len(pos) < 5:
        return []
    near = cKDTree(pos).query(pos, k=5)[1][:, 1:]
    v = pos[near] - pos[:, None]
    out = []
    for i in np.argsort(-strength):
        for (a, b), (c, d) in (((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2))):
            u1, u2 = (v[i, a] - v[i, b]) / 2, (v[i, c] - v[i, d]) / 2
            n1, n2 = np.hypot(*u1), np.hypot(*u2)
            opposite = max(
                np.hypot(*(v[i, a] + v[i, b])) / n1, np.hypot(*(v[i, c] + v[i, d])) / n2
            )
            if opposite < 0.2 and abs(u1 @ u2) < 0.7 * n1 * n2 and 0.6 < n1 / n2 < 1 / 0.6:
                out.append((int(i), np.stack([u1, u2])))
                break
        if len(out) >= limit:
            break
    return out


def _grow(
    pos: np.ndarray, strength: np.ndarray, seed: int, axes: np.ndarray
) -> dict[tuple[int, int], int]:
    """Lattice (i, j) -> dot index grown from ``seed`` along ``axes`` (two steps, px)."""
    tree = cKDTree(pos)
    # The row axis is the more vertical one, both pointing to increasing row / col.
    row = int(np.argmax(np.abs(axes[:, 0]) / np.hypot(*axes.T)))
    a_row, a_col = axes[row], axes[1 - row]
    a_row, a_col = a_row * np.sign(a_row[0] or 1), a_col * np.sign(a_col[1] or 1)
    nodes: dict[tuple[int, int], int] = {(0, 0): seed}
    taken = {seed}
    floor = 0.5 * strength[seed]
    for key, step in (((1, 0), a_row), ((-1, 0), -a_row), ((0, 1), a_col), ((0, -1), -a_col)):
        d, j = tree.query(pos[seed] + step)
        if d < 0.3 * np.hypot(*step) and j not in taken and strength[j] >= floor:
            nodes[key] = int(j)
            taken.add(int(j))
    tried: dict[tuple[int, int], int] = {}
    while True:
        frontier = {
            (i + di, j + dj) for i, j in nodes for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
        }
        added = False
        for i, j in sorted(frontier - nodes.keys()):
            near = [
                (a, b) for a in range(i - 2, i + 3) for b in range(j - 2, j + 3) if (a, b) in nodes
            ]
            if len(near) <= tried.get((i, j), 2):
                continue  # nothing new to predict it from since the last try
            tried[(i, j)] = len(near)
            design = np.array([[1.0, a, b] for a, b in near])
            if np.linalg.matrix_rank(design) < 3:
                continue
            coef = np.linalg.lstsq(design, pos[[nodes[k] for k in near]], rcond=None)[0]
            radius = 0.3 * min(np.hypot(*coef[1]), np.hypot(*coef[2]))
            d, idx = tree.query(np.array([1.0, i, j]) @ coef, k=3, distance_upper_bound=radius)
            for dist, k in zip(d, idx, strict=True):
                if np.isfinite(dist) and int(k) not in taken and strength[k] >= floor:
                    nodes[(i, j)] = int(k)
                    taken.add(int(k))
                    floor = 0.5 * np.median(strength[list(taken)])
                    added = True
                    break
        if not added:
            return nodes


def _largest_rectangle(occ: np.ndarray) -> tuple[int, int, int, int]:
    """(r0, c0, r1, c1) of the largest all-True rectangle (histogram stack, O(R C))."""
    best, box = 0, (0, 0, 0, 0)
    heights = np.zeros(occ.shape[1], int)
    for r in range(occ.shape[0]):
        heights = np.where(occ[r], heights + 1, 0)
        stack: list[tuple[int, int]] = []
        for c in range(occ.shape[1] + 1):
            h = heights[c] if c < occ.shape[1] else 0
            start = c
            while stack and stack[-1][1] >= h:
                s, sh = stack.pop()
                if sh * (c - s) > best:
                    best, box = sh * (c - s), (r - sh + 1, s, r, c - 1)
                start = s
            stack.append((start, h))
    return box


def _candidates(
    image: np.ndarray, pitch_px: float, dot_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integer maxima of the eq. 3 filter and their contrast (fraction of the paper level).

    No sub-pixel refinement here: a few hypotheses are tried on thousands of maxima of
    texture, and 0.3 of a step is a wide enough match for whole pixels.
    """
    kernel = dot_kernel(pitch_px, dot_px / pitch_px)
    response = filter_dots(image, kernel) / kernel[kernel > 0].sum()
    size = 2 * max(1, int(0.35 * pitch_px)) + 1
    peaks = (response == ndi.maximum_filter(response, size)) & (response > 0)
    values = response[peaks]
    if len(values) == 0:
        return np.zeros((0, 2)), np.zeros(0)
    keep = values > max(0.02, 0.2 * np.percentile(values, 99))
    return np.argwhere(peaks)[keep].astype(float), values[keep]


def _search(
    image: np.ndarray, pitch_px: float, dot_px: float
) -> tuple[float, np.ndarray | None, float]:
    """Best complete rectangle for one (pitch, dot) hypothesis: (score, positions, step)."""
    pos, strength = _candidates(image, pitch_px, dot_px)
    best = (0.0, None, pitch_px)
    grown: set[int] = set()
    for seed, axes in _seeds(pos, strength, 40):
        if seed in grown:
            continue
        nodes = _grow(pos, strength, seed, axes)
        grown |= set(nodes.values())
        keys = np.array(list(nodes))
        lo = keys.min(axis=0)
        grid = np.full((*(keys.max(axis=0) - lo + 1), 2), np.nan)
        grid[tuple((keys - lo).T)] = pos[list(nodes.values())]
        r0, c0, r1, c1 = _largest_rectangle(np.isfinite(grid).all(-1))
        rect = grid[r0 : r1 + 1, c0 : c1 + 1]
        if min(rect.shape[:2]) < 3:
            continue
        # Contrast counts twice: a large faint lattice is texture, not the print.
        score = rect.size / 2 * np.median(strength[list(nodes.values())]) ** 2
        if score > best[0]:
            steps = [np.linalg.norm(np.diff(rect, axis=ax), axis=-1).ravel() for ax in (0, 1)]
            best = (score, rect, float(np.median(np.concatenate(steps))))
        if len(grown) > 0.5 * len(pos):
            break
    return best


def find_grid(
    image: np.ndarray, pitch_px: float | None = None, dot_px: float | None = None
) -> FoundGrid:
    """The largest complete rectangle of grid dots in ``image``.

    Parameters
    ----------
    image : ndarray (M, N)
        Grey frame, dark dots on bright paper.
    pitch_px, dot_px : float, optional
        Pitch and dot diameter in px, if known; searched for otherwise.

    Returns
    -------
    FoundGrid
        The grid's dots, corners, pitch and dot size, in the full image's px.

    Raises
    ------
    ValueError
        If no lattice of at least 3 x 3 dots is found.
    """
    full = np.asarray(image, dtype=np.float32)
    f = max(1, int(np.ceil(max(full.shape) / _MAX_SIDE)))
    m, n = (np.array(full.shape) // f) * f
    img = full[:m, :n].reshape(m // f, f, n // f, f).mean(axis=(1, 3)) if f > 1 else full
    hyps = []
    if pitch_px is not None:
        hyps.append((pitch_px / f, (dot_px or 0.4 * pitch_px) / f))
    else:
        try:
            p, _ = estimate_pitch(img)
            hyps.append((p, dot_px / f if dot_px else estimate_dot_diameter(img, p)))
        except ValueError:
            pass  # perspective or clutter smear the spectrum: the ladder below still works
        ladder = np.geomspace(3.0, max(4.0, min(img.shape) / 12), 7)
        hyps += [(2.5 * d, d) for d in ladder]
    best = (0.0, None, 0.0, 0.0)
    for p, d in hyps:
        score, rect, step = _search(img, p, d)
        if score > best[0]:
            best = (score, rect, step, d)
    if best[1] is None:
        raise ValueError("no grid of at least 3 x 3 dots was found; give the ROI corners")
    _, rect, step, d = best
    try:  # a second pass with the grid's own pitch and dot size, measured on the grid
        mask = np.zeros(img.shape, bool)
        lo = np.maximum(np.floor(np.nanmin(rect, axis=(0, 1))).astype(int), 0)
        hi = np.ceil(np.nanmax(rect, axis=(0, 1))).astype(int) + 1
        mask[lo[0] : hi[0], lo[1] : hi[1]] = True
        d2 = estimate_dot_diameter(img, step, mask)
        score, rect2, step2 = _search(img, step, d2)
        if rect2 is not None and rect2.size >= rect.size:
            rect, step, d = rect2, step2, d2
    except ValueError:
        pass
    start = rect.reshape(-1, 2) * f + (f - 1) / 2
    refined, ok, _ = refine_subpixel(full, start, d * f / 2, step * f)
    positions = np.where(ok[:, None], refined, start).reshape(rect.shape)
    corners = np.array([positions[0, 0], positions[0, -1], positions[-1, -1], positions[-1, 0]])
    return FoundGrid(positions, order_corners(corners), step * f, d * f)


def propose_roi(image: np.ndarray) -> np.ndarray:
    """Four corner dots (row, col) of the largest complete grid, ordered TL, TR, BR, BL.

    The ROI the user would otherwise click: feed it to
    :func:`setup_first_frame` / :func:`analyze`. See
    :func:`find_grid` for the grid itself and the search.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Grey frame, dark dots on bright paper.

    Returns
    -------
    ndarray of shape (4, 2)
        The corner dots (row, col) px.

    Raises
    ------
    ValueError
        No grid of at least 3 x 3 dots is found.
    """
    return find_grid(image).corners
