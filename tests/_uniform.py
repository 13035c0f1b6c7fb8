"""An analysis of a known uniform strain history, without rendering a frame per time.

One generated frame sets up the grid (:func:`setup_first_frame`); every later frame's markers
are frame 0's stretched by ``eps`` along the rows about the fixed clamp below the grid (and
``-poisson * eps`` across), so the analysis's ``mean_strain_y`` is ``eps`` by construction and
any frame rate costs no image.
"""

from __future__ import annotations

import numpy as np

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.engine import Analysis, Parameters, Tracks, measure, setup_first_frame


def uniform_analysis(eps: np.ndarray, poisson: float = 0.3, noise_px: float = 0.0) -> Analysis:
    """The analysis of frames strained by ``eps`` (one per frame, eps[0] = 0 for a rest)."""
    seq = sp.rig_sequence(np.zeros(1))
    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    first = setup_first_frame(seq.frames[0], seq.corners, params)
    p0, v0 = first.assignment.positions, first.assignment.valid
    clamp = np.nanmax(p0[..., 0]) + 0.5 * seq.spec.pitch_px
    centre_col = np.nanmean(p0[..., 1])
    e = np.asarray(eps, float)[:, None, None]
    pos = np.empty((len(e), *p0.shape))
    pos[..., 0] = clamp + (p0[..., 0] - clamp) * (1 + e)
    pos[..., 1] = centre_col + (p0[..., 1] - centre_col) * (1 - poisson * e)
    rng = np.random.default_rng(7)
    pos[1:] += rng.normal(0.0, noise_px, pos[1:].shape) if noise_px else 0.0
    valid = np.broadcast_to(v0, pos.shape[:3]).copy()
    strength = np.broadcast_to(first.strength, pos.shape[:3]).copy()
    return measure(Tracks(first, params, pos, valid, strength))
