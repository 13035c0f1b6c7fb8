"""Generated full-size frames for ``bench_fullsize.py``: rendered once, cached as DNG.

A 6240 x 4160 frame at 174 px/mm takes several seconds to render, so each frame of the
sequence is rendered once (:mod:`napari_paperstrain.engine.synth._paper`, exact dot centres),
mosaicked into an RGGB Bayer pattern with unequal channel gains (a camera without white
balance), quantised to 12 bits and written as an uncompressed CFA DNG that LibRaw reads.
Both RAW routes of :func:`~napari_paperstrain.engine.io._frames.read_frame` then run on the
very frame whose truth is known, and rawpy's decode time is that of the same frame.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import synth

# Re-exported: the DNG writer lives in the package, shared with the GUI tests.
from napari_paperstrain.engine.synth import GAINS, write_dng

__all__ = ["FullSizeSequence", "full_sequence", "full_spec", "write_dng"]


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
            scene = scene or synth.draw_scene(spec)
            tmp = path.with_suffix(".part")
            write_dng(tmp, synth.render_frame(spec, motion, i, scene))
            tmp.replace(path)
        paths.append(path)
    g0 = synth.grid_centres(spec)
    centre = synth.image_centre(spec)
    truth = np.stack([mo.apply(g0.reshape(-1, 2), centre).reshape(g0.shape) for mo in motions])
    corners = np.array([g0[0, 0], g0[0, -1], g0[-1, -1], g0[-1, 0]])
    return FullSizeSequence(paths, truth, corners, spec)
