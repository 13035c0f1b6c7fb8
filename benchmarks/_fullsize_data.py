"""Generated full-size frames for ``bench_fullsize.py``: rendered once, cached as DNG.

A 6240 x 4160 frame at 174 px/mm takes several seconds to render, so each frame of the
sequence is rendered once (:mod:`napari_paperstrain.engine.synth`, exact dot centres),
mosaicked into an RGGB Bayer pattern with unequal channel gains (a camera without white
balance), quantised to 12 bits and written as an uncompressed CFA DNG that LibRaw reads.
Both RAW routes of :func:`~napari_paperstrain.engine.frames.read_frame` then run on the
very frame whose truth is known, and rawpy's decode time is that of the same frame.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tifffile

from napari_paperstrain.engine import synth

BLACK, WHITE = 200, 4095
# R, G / G, B gains of the scene's grey on the photosites (camera RGB, no white balance).
GAINS = np.array([[0.6, 1.0], [1.0, 0.8]])


def full_spec(seed: int = 9) -> synth.PaperSpec:
    """The paper's camera: 6240 x 4160 px (rows x cols = 4160 x 6240), 174 px/mm, 14 x 30 dots."""
    return synth.PaperSpec(
        shape=(4160, 6240),
        res_px_per_mm=174.0,
        dot_mm=0.25,
        n_rows=14,
        n_cols=30,
        blur_px=1.5,
        texture=0.015,
        falloff=0.1,
        noise_sigma=0.004,
        seed=seed,
    )


@dataclass(frozen=True)
class FullSizeSequence:
    """Cached DNG files, the true dot centres (F, R, C, 2) and the ROI corners of frame 0."""

    paths: list[Path]
    truth: np.ndarray
    corners: np.ndarray
    spec: synth.PaperSpec


def _dng_tags() -> list[tuple]:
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


def write_dng(path: Path, grey: np.ndarray) -> None:
    """Mosaic a grey scene (M, N) in [0, 1] and write it as a 12-bit CFA DNG."""
    m, n = grey.shape
    gain = np.tile(GAINS, (m // 2, n // 2))
    mosaic = np.round(BLACK + gain * grey * (WHITE - BLACK)).astype(np.uint16)
    tifffile.imwrite(
        path, mosaic, photometric=32803, subfiletype=0, extratags=_dng_tags(), metadata=None
    )


def full_sequence(n_frames: int, strain: float = 0.01, cache: Path | None = None):
    """A tensile test (``strain`` at the last frame, Poisson's ratio 0.25) as cached DNGs."""
    spec = full_spec()
    motions = synth.motion_series("tensile", n_frames, strain)
    key = hashlib.sha1(repr((spec, n_frames, strain, GAINS.tolist())).encode()).hexdigest()[:10]
    folder = cache or Path(tempfile.gettempdir()) / f"paperstrain-fullsize-{key}"
    folder.mkdir(parents=True, exist_ok=True)
    scene = None
    paths = []
    for i, motion in enumerate(motions):
        path = folder / f"frame_{i:03d}.dng"
        if not path.exists():
            scene = scene or synth._draw_scene(spec)
            tmp = path.with_suffix(".part")
            write_dng(tmp, synth.render_frame(spec, motion, i, scene))
            tmp.replace(path)
        paths.append(path)
    g0 = synth.grid_centres(spec)
    centre = synth.image_centre(spec)
    truth = np.stack([mo.apply(g0.reshape(-1, 2), centre).reshape(g0.shape) for mo in motions])
    corners = np.array([g0[0, 0], g0[0, -1], g0[-1, -1], g0[-1, 0]])
    return FullSizeSequence(paths, truth, corners, spec)
