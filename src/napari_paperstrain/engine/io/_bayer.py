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
``"balanced"`` (full resolution)
    The ``"mosaic"`` route's filter differs from one position of the Bayer quad to the
    next (a red site weighs its own photosite by ``w_R``, a green one by ``w_G``), and a
    grey print gives the three channels different levels, so the frame carries a fixed
    2-px pattern that sharp dots lock onto: an accuracy audit measured 0.015 to 0.029 px
    of displacement error at 0.5 px of optical blur (0.0008 px without the mosaic), and
    350 to 400 microstrain of local strain at 5 %. Here each of the four photosite
    positions is scaled so that the paper (the frame's 90th percentile of that position)
    has one level, then one and the same 3x3 binomial filter ``[1 2 1] x [1 2 1] / 16``
    is applied at every photosite: on a grey print that is a blur the same everywhere,
    and the pattern is gone (0.0004 to 0.0006 px). The gains are measured on each frame
    (a quantile of a quarter of its photosites), so no frame depends on another.
``"bayer2x2"`` (half resolution)
    Each 2x2 quad becomes one pixel: the grey weights on R, mean(G1, G2) and B. No
    interpolation, but pixel (i, j) covers full-frame rows 2i..2i+1 and cols 2j..2j+1;
    an odd last row or column is dropped. Its centre is not (2i + 0.5, 2j + 0.5): the
    four photosites weigh unequally (R 0.21, each G 0.36, B 0.07, times the channel
    levels), so for RGGB and a grey print it is near (2i + 0.43, 2j + 0.43), and the
    aperture is asymmetric (an accuracy audit: 0.04 to 0.09 full-frame px of offset,
    and 0.008 to 0.047 px of pixel locking on sharp dots). Displacements, and so
    strains, do not see a fixed offset.

Both need a flat 2x2 RGB Bayer sensor (not X-Trans, Foveon or a 4-colour filter) and raise
:class:`~.io.FrameError` otherwise. Blocks of rows keep the work in the core's
cache, with per pixel the same float32 arithmetic as whole-frame passes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import rawpy

from napari_paperstrain.engine.io._frame_error import GREY_WEIGHTS, frame_error

__all__ = ["balanced_grey", "bin_bayer", "mosaic_grey"]

_BIN_BLOCK_PIXELS = 1 << 16  # binning block (output pixels): ~1 MB of photosites and grey
_MOSAIC_BLOCK_ROWS = 16  # rows of each colour plane per block: the planes stay in cache
_BINOMIAL = np.array([0.25, 0.5, 0.25], np.float32)
_BALANCED_BLOCK_ROWS = 32  # rows per block of the balanced route (with a halo row each side)
#: The quantile of each photosite position taken as the paper's level: paper covers most
#: of a tensile-test frame, and the brightest tenth may be specular glare.
PAPER_QUANTILE = 0.9
#: Below this paper level (a frame nearly black) the photosites are not balanced: the
#: quantiles would measure noise.
MIN_PAPER_LEVEL = 0.02


def _bayer_sites(raw: rawpy.RawPy, path: Path, route: str) -> list[tuple]:
    """``(dy, dx, colour, black, white - black)`` of the four photosites of the quad."""
    desc, pattern = raw.color_desc.decode(), raw.raw_pattern
    flat_2x2 = (
        raw.raw_type == rawpy.RawType.Flat and pattern is not None and pattern.shape == (2, 2)
    )
    quad = raw.raw_colors_visible[:2, :2] if flat_2x2 else np.zeros((0, 0), int)
    if len(desc) != 4 or sorted(desc[c] for c in quad.ravel()) != ["B", "G", "G", "R"]:
        raise frame_error(path, f"raw_route={route!r} needs a 2x2 RGB Bayer sensor; use 'linear'")
    black = np.asarray(raw.black_level_per_channel, np.float32)
    white = np.float32(raw.white_level)
    sites = []
    for dy, dx in ((0, 0), (0, 1), (1, 0), (1, 1)):
        c = int(quad[dy, dx])
        sites.append((dy, dx, desc[c], black[c], white - black[c]))  # float32, as the frame
    return sites


def bin_bayer(raw: rawpy.RawPy, path: Path) -> np.ndarray:
    """The ``"bayer2x2"`` route: one grey pixel per 2x2 quad, float32 in [0, 1].

    Parameters
    ----------
    raw : rawpy.RawPy
        The opened RAW file; only read.
    path : Path
        Its path, named in the error.

    Returns
    -------
    ndarray of shape (M // 2, N // 2), float32 in [0, 1]
        Each 2x2 quad of LibRaw's visible area, its photosites scaled between their black
        and white levels and weighted by ``GREY_WEIGHTS`` (the two greens half each).

    Raises
    ------
    FrameError
        Not a 2x2 RGB Bayer sensor.
    """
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

    Parameters
    ----------
    raw : rawpy.RawPy
        The opened RAW file; only read.
    path : Path
        Its path, named in the error.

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
        raise frame_error(
            path, f"holds {m} x {n} photosites, too few to interpolate; use 'linear'"
        )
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


def _balance(data: np.ndarray, sites: list[tuple]) -> tuple[np.ndarray, ...]:
    """Per row parity and column: the black level, the white level and the factor
    ``gain / span`` that takes a photosite to its balanced level; each (2, N) float32."""
    n = data.shape[1]
    levels = {}
    for dy, dx, _, lo, span in sites:
        # A sixteenth of the position's photosites gives its quantile to 1e-3.
        sample = data[dy::8, dx::8].astype(np.float32)
        levels[(dy, dx)] = float(np.clip((np.quantile(sample, PAPER_QUANTILE) - lo) / span, 0, 1))
    paper = min(levels.values())
    black, white, factor = (np.empty((2, n), np.float32) for _ in range(3))
    for dy, dx, _, lo, span in sites:
        gain = paper / levels[(dy, dx)] if paper > MIN_PAPER_LEVEL else 1.0
        black[dy, dx::2], white[dy, dx::2] = lo, lo + span
        factor[dy, dx::2] = np.float32(gain) / span
    return black, white, factor


def _binomial(block: np.ndarray) -> np.ndarray:
    """``[1 2 1] x [1 2 1] / 16`` of the rows ``block[1:-1]`` (the first and last rows of
    ``block`` are their neighbours), its columns mirrored about the edge ones."""
    half, quarter = np.float32(0.5), np.float32(0.25)
    along = block * half
    along[:, 1:-1] += (block[:, :-2] + block[:, 2:]) * quarter
    along[:, 0] += block[:, 1] * half
    along[:, -1] += block[:, -2] * half
    out = along[1:-1] * half
    out += (along[:-2] + along[2:]) * quarter
    return out


def balanced_grey(raw: rawpy.RawPy, path: Path) -> np.ndarray:
    """The ``"balanced"`` route: photosites balanced on the paper, one binomial filter.

    Parameters
    ----------
    raw : rawpy.RawPy
        The opened RAW file; only read.
    path : Path
        Its path, named in the error.

    Returns
    -------
    ndarray of shape (M, N), float32 in [0, 1]
        LibRaw's visible area; the paper at the level of the darkest photosite position
        (so that no photosite is scaled above 1).

    Raises
    ------
    FrameError
        Not a 2x2 RGB Bayer sensor, or fewer than 3 x 3 photosites.

    Notes
    -----
    Blocks of rows, each with its neighbour row either side (the mosaic mirrored about
    its edge photosite, which keeps the Bayer parity), are normalised, balanced and
    filtered along the rows and then the columns, so that every pass runs in the core's
    cache: whole-frame passes took three times as long at 26 MP.
    """
    sites = _bayer_sites(raw, path, "balanced")
    data = raw.raw_image_visible
    m, n = data.shape
    if m < 3 or n < 3:
        raise frame_error(path, f"holds {m} x {n} photosites, too few to filter; use 'linear'")
    black, white, factor = _balance(data, sites)
    grey = np.empty((m, n), np.float32)
    for r0 in range(0, m, _BALANCED_BLOCK_ROWS):
        r1 = min(r0 + _BALANCED_BLOCK_ROWS, m)
        rows = np.abs(np.arange(r0 - 1, r1 + 1))  # row -1 mirrors row 1 ...
        rows = np.where(rows > m - 1, 2 * (m - 1) - rows, rows)  # ... row m, row m - 2
        block = data[rows].astype(np.float32)
        parity = rows % 2
        np.clip(block, black[parity], white[parity], out=block)
        block -= black[parity]
        block *= factor[parity]
        grey[r0:r1] = _binomial(block)
    return grey
