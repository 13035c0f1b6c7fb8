"""Sequences from a given image moved by known affine motions (section 2.4's route).

The paper enlarges a real image 50 times, warps it and reduces it again. Here each output
pixel is the average of ``oversample**2`` samples of a cubic B-spline of the source,
taken at the points of the output pixel mapped back through the inverse motion: the
same idea (an area-integrating camera looking at a smoothly interpolated scene) without
holding a 50-times enlarged image in memory.

The interpolation itself is not exact: for verification at the 0.001 px level use the
exact renderer of :mod:`.synth`; this route is for checking the tracker on *your own*
photographs of printed paper, with a known motion.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from napari_paperstrain.engine.synth._paper import Motion

__all__ = ["expected_positions", "warp_image", "warp_sequence"]


def warp_image(
    image: np.ndarray,
    motion: Motion,
    centre: np.ndarray | None = None,
    oversample: int = 4,
    coefficients: np.ndarray | None = None,
) -> np.ndarray:
    """The image seen after the material moved by ``motion`` about ``centre``.

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Source grey image (frame 0).
    motion : Motion
        ``x = A (X - centre) + centre + offset`` from source to output (row, col).
    centre : ndarray of shape (2,), optional
        Centre of the motion; the image centre by default.
    oversample : int
        Samples per output pixel along each axis (pixel integration).
    coefficients : ndarray, optional
        ``scipy.ndimage.spline_filter(image, 3)``, to reuse over a sequence.

    Returns
    -------
    ndarray of shape (M, N), float32
    """
    img = np.asarray(image, dtype=np.float64)
    m, n = img.shape
    centre = np.array([(m - 1) / 2, (n - 1) / 2]) if centre is None else np.asarray(centre)
    if coefficients is None:
        coefficients = ndimage.spline_filter(img, order=3, mode="mirror")
    inv = np.linalg.inv(np.asarray(motion.matrix, dtype=float))
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    out = np.zeros((m, n))
    cols = np.arange(n)
    # Row blocks keep the sample arrays to a few tens of MB whatever the image size.
    block = max(1, 2_000_000 // (n * oversample * oversample))
    for r0 in range(0, m, block):
        rows = np.arange(r0, min(r0 + block, m))
        y = (rows[:, None] + sub[None, :]).ravel()
        x = (cols[:, None] + sub[None, :]).ravel()
        yy, xx = np.meshgrid(y, x, indexing="ij")
        dy = yy - centre[0] - motion.offset[0]
        dx = xx - centre[1] - motion.offset[1]
        src_y = inv[0, 0] * dy + inv[0, 1] * dx + centre[0]
        src_x = inv[1, 0] * dy + inv[1, 1] * dx + centre[1]
        vals = ndimage.map_coordinates(
            coefficients, [src_y, src_x], order=3, mode="mirror", prefilter=False
        )
        vals = vals.reshape(len(rows), oversample, n, oversample)
        out[rows] = vals.mean(axis=(1, 3))
    return np.clip(out, 0, 1).astype(np.float32)


def warp_sequence(
    image: np.ndarray,
    motions: Sequence[Motion],
    centre: np.ndarray | None = None,
    oversample: int = 4,
) -> list[np.ndarray]:
    """:func:`warp_image` for every motion (frame 0 is resampled too, for consistency).

    Parameters
    ----------
    image : ndarray of shape (M, N)
        Source grey image.
    motions : sequence of Motion
        One per frame.
    centre : ndarray of shape (2,), optional
        Centre of the motions; the image centre by default.
    oversample : int, optional
        Samples per output pixel along each axis.

    Returns
    -------
    list of ndarray of shape (M, N), float32
        One frame per motion.
    """
    coefficients = ndimage.spline_filter(np.asarray(image, dtype=np.float64), 3, mode="mirror")
    return [warp_image(image, mo, centre, oversample, coefficients) for mo in motions]


def expected_positions(
    first: np.ndarray, motions: Sequence[Motion], centre: np.ndarray
) -> np.ndarray:
    """Where markers found at ``first`` (R, C, 2) in frame 0 must be in every frame.

    Parameters
    ----------
    first : ndarray of shape (R, C, 2)
        Markers found in frame 0, (row, col) px.
    motions : sequence of Motion
        The motion of each frame from the source image.
    centre : ndarray of shape (2,)
        Centre of the motions.

    Returns
    -------
    ndarray of shape (F, R, C, 2)
        Their true positions in every frame.
    """
    flat = np.asarray(first, dtype=float).reshape(-1, 2)
    base = motions[0]
    # Undo frame 0's own motion first, so the prediction is relative to the source.
    src = (flat - centre - base.offset) @ np.linalg.inv(base.matrix).T + centre
    return np.stack([mo.apply(src, centre).reshape(first.shape) for mo in motions])
