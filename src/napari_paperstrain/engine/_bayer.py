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

from pathlib import Path

import numpy as np
import rawpy

from ._frame_error import GREY_WEIGHTS, _fail

__all__ = ["bin_bayer", "mosaic_grey"]

_BIN_BLOCK_PIXELS = 1 << 16  # binning block (output pixels): ~1 MB of photosites and grey
_MOSAIC_BLOCK_PIXELS = 1 << 17  # mosaic block (photosites): about 1.5 MB of buffers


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


def mosaic_grey(raw: rawpy.RawPy, path: Path) -> np.ndarray:
    """The ``"mosaic"`` route: the ``"linear"`` route's grey frame, straight from the mosaic.

    Returns
    -------
    ndarray of shape (M, N), float32 in [0, 1]
        LibRaw's visible area, as the ``"linear"`` route gives it.
    """
    sites = _bayer_sites(raw, path, "mosaic")
    data = raw.raw_image_visible
    m, n = data.shape
    if m < 2 or n < 2:
        raise _fail(path, f"holds {m} x {n} photosites, too few to interpolate; use 'linear'")
    wr, wg, wb = (np.float32(w) for w in GREY_WEIGHTS)
    other = {"R": wb, "B": wr}
    # Per quad position: weights of (own, row pair, column pair, diagonals), halves and
    # quarters folded in. A green site's row neighbours have the colour of the site
    # beside it in the quad, its column neighbours the colour below or above it.
    colour = {(dy, dx): c for dy, dx, c, _, _ in sites}
    weights = {}
    for (dy, dx), c in colour.items():
        if c == "G":
            beside = colour[(dy, 1 - dx)]
            row_w = wr if beside == "R" else wb
            col_w = wb if beside == "R" else wr
            weights[(dy, dx)] = (wg, 0.5 * row_w, 0.5 * col_w, np.float32(0.0))
        else:
            weights[(dy, dx)] = (wr if c == "R" else wb, 0.25 * wg, 0.25 * wg, 0.25 * other[c])
    grey = np.empty((m, n), np.float32)
    step = max(2, _MOSAIC_BLOCK_PIXELS // n // 2 * 2)  # even: every block starts on row parity 0
    # The block's photosites, normalised, with one mirrored row above and below and one
    # mirrored column each side (row -1 is row 1: the Bayer phase is kept). Buffer row j
    # is photosite row r0 - 1 + j, buffer column k photosite column k - 1.
    buf = np.empty((step + 2, n + 2), np.float32)
    tmp = np.empty(((step + 1) // 2, (n + 1) // 2), np.float32)
    for r0 in range(0, m, step):
        r1 = min(r0 + step, m)
        h = r1 - r0
        b = buf[: h + 2]
        b[1 : h + 1, 1:-1] = data[r0:r1]
        b[0, 1:-1] = data[r0 - 1 if r0 > 0 else 1]
        b[h + 1, 1:-1] = data[r1 if r1 < m else m - 2]
        for dy, dx, _, lo, span in sites:
            v = b[(dy + 1) % 2 :: 2, 1 + dx : n + 1 : 2]
            v -= lo
            v *= np.float32(1.0) / span
            np.clip(v, 0.0, 1.0, out=v)
        b[:, 0], b[:, n + 1] = b[:, 2], b[:, n - 1]
        for (dy, dx), (w_own, w_row, w_col, w_diag) in weights.items():
            rows, below, above = slice(1 + dy, h + 1, 2), slice(dy, h, 2), slice(2 + dy, h + 2, 2)
            cols, left, right = slice(1 + dx, n + 1, 2), slice(dx, n, 2), slice(2 + dx, n + 2, 2)
            out = grey[r0 + dy : r1 : 2, dx::2]
            t = tmp[: out.shape[0], : out.shape[1]]
            np.multiply(b[rows, cols], w_own, out=out)
            np.add(b[rows, left], b[rows, right], out=t)
            if w_row == w_col:  # a red or blue site: its four edge neighbours are green
                t += b[below, cols]
                t += b[above, cols]
                t *= np.float32(w_row)
                out += t
                np.add(b[below, left], b[below, right], out=t)
                t += b[above, left]
                t += b[above, right]
                t *= np.float32(w_diag)
            else:
                t *= np.float32(w_row)
                out += t
                np.add(b[below, cols], b[above, cols], out=t)
                t *= np.float32(w_col)
            out += t
    return np.clip(grey, 0.0, 1.0, out=grey)
