"""Grey frames straight from a 2x2 Bayer mosaic: the ``"mosaic"`` and ``"bayer2x2"`` routes.

Both read LibRaw's photosites (``raw_image_visible``) and do in numpy what the grey image
needs, without LibRaw's RGB output. Every photosite is first normalised as in the
``"linear"`` route: ``(raw - black) / (white - black)`` with its channel's black level,
clipped to [0, 1].

``"mosaic"`` (full resolution)
    The ``"linear"`` route is LibRaw's bilinear demosaic followed by the grey weights, two
    linear filters; applied at once to the mosaic they are one 3x3 filter per position in
    the Bayer quad. At a red (blue) photosite: ``w_R R + w_G (mean of its 4 edge
    neighbours) + w_B (mean of its 4 diagonal ones)`` (R and B swapped); at a green one,
    the two neighbours along its row give the colour of that row and the two along its
    column the other. This is LibRaw's ``lin_interpolate`` (edge neighbours weigh 2,
    diagonal ones 1, divided by the sum for each colour), so away from the border the
    frame equals the ``"linear"`` route's to LibRaw's 16-bit rounding (2.5e-5 measured on
    the real Canon, Blackmagic and generated DNG files); the outermost row and column
    mirror their neighbours where LibRaw averages the neighbours it has. No RGB image is
    made: reading a 26 MP frame costs the unpack and one pass over blocks of rows.
``"bayer2x2"`` (half resolution)
    Each 2x2 quad becomes one pixel: the grey weights on R, mean(G1, G2) and B. No
    interpolation, but pixel (i, j) covers full-frame rows 2i..2i+1 and cols 2j..2j+1
    (centre (2i + 0.5, 2j + 0.5)); an odd last row or column is dropped.

Both need a flat 2x2 RGB Bayer sensor (not X-Trans, Foveon or a 4-colour filter) and raise
:class:`~._frame_error.FrameError` otherwise. Blocks of rows keep the work in the core's
cache, with per pixel the same float32 arithmetic as whole-frame passes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import rawpy

from ._frame_error import GREY_WEIGHTS, _fail

__all__ = ["bin_bayer", "mosaic_grey"]

_BIN_BLOCK_PIXELS = 1 << 16  # binning block (output pixels): ~1 MB of photosites and grey
_MOSAIC_BLOCK_ROWS = 16  # rows of each colour plane per block: the planes stay in cache


def _bayer_sites(raw: rawpy.RawPy, path: Path, route: str) -> list[tuple]:
    """``(dy, dx, colour, black, white - black)`` of the four photosites of the quad."""
    desc, pattern = raw.color_desc.decode(), raw.raw_pattern
    flat_2x2 = (
        raw.raw_type == rawpy.RawType.Flat and pattern is not None and pattern.shape == (2, 2)
    )
    quad = raw.raw_colors_visible[:2, :2] if flat_2x2 else np.zeros((0, 0), int)
    if len(desc) != 4 or sorted(desc[c] for c in quad.ravel()) != ["B", "G", "G", "R"]:
        raise _fail(path, f"raw_route={route!r} needs a 2x2 RGB Bayer sensor; use 'linear'")
    black = np.asarray(raw.black_level_per_channel, np.float32)
    white = np.float32(raw.white_level)
    sites = []
    for dy, dx in ((0, 0), (0, 1), (1, 0), (1, 1)):
        c = int(quad[dy, dx])
        sites.append((dy, dx, desc[c], black[c], white - black[c]))  # float32, as the frame
    return sites


def bin_bayer(raw: rawpy.RawPy, path: Path) -> np.ndarray:
    """The ``"bayer2x2"`` route: one grey pixel per 2x2 quad, float32 in [0, 1]."""
    sites = _bayer_sites(raw, path, "bayer2x2")
    data = raw.raw_image_visible  # a view into LibRaw's memory: only read here
    m, n = data.shape[0] // 2 * 2, data.shape[1] // 2 * 2
    weight = {"R": GREY_WEIGHTS[0], "G": GREY_WEIGHTS[1] / 2, "B": GREY_WEIGHTS[2]}
    grey = np.zeros((m // 2, n // 2), np.float32)
    rows = max(2, _BIN_BLOCK_PIXELS // max(n // 2, 1) * 2)
    for r0 in range(0, m, rows):
        out = grey[r0 // 2 : (r0 + rows) // 2]
        for dy, dx, colour, lo, span in sites:
            site = data[r0 + dy : min(r0 + rows, m) : 2, dx:n:2].astype(np.float32)
            site -= lo
            np.clip(site, 0, span, out=site)
            site *= np.float32(weight[colour]) / span
            out += site
    return np.clip(grey, 0.0, 1.0, out=grey)


def _planes(data: np.ndarray, sites: list[tuple], rows: np.ndarray, widths: dict) -> dict:
    """The four colour planes of photosite rows ``2 * rows + dy``, normalised, each with
    one repeated column either side (the mosaic mirrored about its edge photosite)."""
    planes = {}
    for dy, dx, _, lo, span in sites:
        idx = np.clip(rows, 0, (data.shape[0] - 1 - dy) // 2)
        plane = np.empty((len(idx), widths[dx] + 2), np.float32)
        core = plane[:, 1:-1]
        np.copyto(core, data[2 * idx + dy, dx::2], casting="unsafe")
        core -= lo
        core *= np.float32(1.0) / span
        np.clip(core, 0.0, 1.0, out=core)
        plane[:, 0], plane[:, -1] = plane[:, 1], plane[:, -2]
        planes[(dy, dx)] = plane
    return planes


def _neighbours(
    planes: dict, dy: int, dx: int, h: int, w: int
) -> Callable[[int, int], np.ndarray]:
    """``near(s, t)``: the (h, w) photosites at offset (s, t) of quad position (dy, dx)."""

    def near(s: int, t: int) -> np.ndarray:
        r, q = 1 + (dy + s) // 2, 1 + (dx + t) // 2
        return planes[((dy + s) % 2, (dx + t) % 2)][r : r + h, q : q + w]

    return near


def mosaic_grey(raw: rawpy.RawPy, path: Path) -> np.ndarray:
    """The ``"mosaic"`` route: the ``"linear"`` route's grey frame, straight from the mosaic.

    Returns
    -------
    ndarray of shape (M, N), float32 in [0, 1]
        LibRaw's visible area, as the ``"linear"`` route gives it.

    Notes
    -----
    The mosaic is split into its four colour planes (contiguous, so that every sum below
    runs on whole rows), a block of rows at a time. Photosite (2i + dy + s, 2j + dx + t),
    a neighbour of the output pixel (i, j) of quad position (dy, dx), is element
    (i + (dy + s) // 2, j + (dx + t) // 2) of plane ((dy + s) % 2, (dx + t) % 2); mirroring
    the mosaic about its edge photosite repeats each plane's edge row and column.
    """
    sites = _bayer_sites(raw, path, "mosaic")
    data = raw.raw_image_visible
    m, n = data.shape
    if m < 2 or n < 2:
        raise _fail(path, f"holds {m} x {n} photosites, too few to interpolate; use 'linear'")
    wr, wg, wb = (np.float32(w) for w in GREY_WEIGHTS)
    colour = {(dy, dx): c for dy, dx, c, _, _ in sites}
    heights = {dy: len(range(dy, m, 2)) for dy in (0, 1)}
    widths = {dx: len(range(dx, n, 2)) for dx in (0, 1)}
    grey = np.empty((m, n), np.float32)
    for i0 in range(0, heights[0], _MOSAIC_BLOCK_ROWS):
        i1 = min(i0 + _MOSAIC_BLOCK_ROWS, heights[0])
        planes = _planes(data, sites, np.arange(i0 - 1, i1 + 1), widths)
        for (dy, dx), c in colour.items():
            h, w = min(i1, heights[dy]) - i0, widths[dx]
            if h <= 0:
                continue
            near = _neighbours(planes, dy, dx, h, w)
            if c == "G":  # row neighbours of the colour beside it in the quad
                beside = colour[(dy, 1 - dx)]
                w_row, w_col = (wr, wb) if beside == "R" else (wb, wr)
                g = near(0, 0) * wg
                t = near(0, -1) + near(0, 1)
                t *= np.float32(0.5) * w_row
                g += t
                np.add(near(-1, 0), near(1, 0), out=t)
                t *= np.float32(0.5) * w_col
            else:  # red or blue: four green edge neighbours, four diagonal ones
                own, diagonal = (wr, wb) if c == "R" else (wb, wr)
                g = near(0, 0) * own
                t = near(0, -1) + near(0, 1)
                t += near(-1, 0)
                t += near(1, 0)
                t *= np.float32(0.25) * wg
                g += t
                np.add(near(-1, -1), near(-1, 1), out=t)
                t += near(1, -1)
                t += near(1, 1)
                t *= np.float32(0.25) * diagonal
            g += t
            grey[2 * i0 + dy : 2 * (i0 + h) + dy : 2, dx::2] = g
    return np.clip(grey, 0.0, 1.0, out=grey)
