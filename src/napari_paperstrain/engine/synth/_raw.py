"""Generated frames written as camera RAW files: a real Bayer DNG that LibRaw reads.

A generated grey scene (e.g. a frame of :mod:`.synth`, whose dot centres are known) is
mosaicked into an RGGB Bayer pattern with unequal channel gains (a camera without white
balance), quantised to 12 bits above a black level and written as an uncompressed CFA
DNG. Reading it back with :func:`~.io.read_frame` then runs the RAW route (rawpy /
LibRaw demosaicing) on a frame whose truth is known, which the real photographs in
``../shared/data/raw`` cannot give (they hold no dot grid). The full-size benchmark and
the GUI tests both write their RAW sequences with :func:`write_dng`.
"""

from __future__ import annotations

import os

import numpy as np
import tifffile

__all__ = ["GAINS", "write_dng"]

#: Black and white levels of the 12-bit sensor data.
BLACK, WHITE = 200, 4095
#: R, G / G, B gains of the scene's grey on the photosites (camera RGB, no white balance).
GAINS = np.array([[0.6, 1.0], [1.0, 0.8]])


def _dng_tags() -> list[tuple]:
    # The fewest tags LibRaw needs to take the file for a CFA DNG (identity colour matrix:
    # the grey weights of the RAW route then see the gains above, as from a real camera).
    unit = (10000, 10000)
    matrix = (*unit, 0, 10000, 0, 10000, 0, 10000, *unit, 0, 10000, 0, 10000, 0, 10000, *unit)
    return [
        (50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
        (50708, "s", 0, "paperstrain synthetic", True),  # UniqueCameraModel
        (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, "B", 4, (0, 1, 1, 2), True),  # CFAPattern: RGGB
        (50710, "B", 3, (0, 1, 2), True),  # CFAPlaneColor
        (50711, "H", 1, 1, True),  # CFALayout: rectangular
        (50714, "H", 1, BLACK, True),  # BlackLevel
        (50717, "H", 1, WHITE, True),  # WhiteLevel
        (50721, "2i", 9, matrix, True),  # ColorMatrix1 (identity)
        (50778, "H", 1, 21, True),  # CalibrationIlluminant1: D65
    ]


def write_dng(path: str | os.PathLike[str], grey: np.ndarray) -> None:
    """Mosaic a grey scene and write it as a 12-bit CFA DNG.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write (any name; give it a ``.dng`` suffix for the frame readers).
    grey : ndarray of shape (M, N)
        Scene grey values in [0, 1]; M and N even (one RGGB quad per 2 x 2 pixels).

    Raises
    ------
    ValueError
        ``grey`` is not 2-D or has an odd side (the Bayer pattern would be cut).
    """
    grey = np.asarray(grey, float)
    if grey.ndim != 2 or grey.shape[0] % 2 or grey.shape[1] % 2:
        raise ValueError(f"write_dng needs a 2-D frame with even sides, not {grey.shape}")
    m, n = grey.shape
    gain = np.tile(GAINS, (m // 2, n // 2))
    mosaic = np.round(BLACK + gain * np.clip(grey, 0.0, 1.0) * (WHITE - BLACK))
    tifffile.imwrite(
        path,
        mosaic.astype(np.uint16),
        photometric=32803,  # CFA
        subfiletype=0,
        extratags=_dng_tags(),
        metadata=None,
    )
