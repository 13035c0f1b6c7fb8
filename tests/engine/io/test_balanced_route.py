"""The ``"balanced"`` RAW route: photosites balanced on the paper, one binomial filter.

LibRaw's bilinear demosaic and the grey weights (the ``"linear"`` and ``"mosaic"``
routes) weigh each position of the Bayer quad differently, and a grey print gives the
channels different levels: a fixed 2-px pattern that sharp dots lock onto. An accuracy
audit measured 0.015 px of displacement error at 0.5 px of blur through the mosaic, and
0.0004 px through the balanced route.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import rawpy
from scipy.ndimage import correlate1d

import napari_paperstrain.engine.io._bayer as _bayer
import napari_paperstrain.engine.synth._raw as synth_raw
from _frames import assert_frame
from napari_paperstrain.engine import Parameters, analyze, synth
from napari_paperstrain.engine.io import read_frame


def _fake_raw(data: np.ndarray, pattern, blacks, white: int = 4095) -> SimpleNamespace:
    colours = np.tile(np.array(pattern), (data.shape[0] // 2 + 1, data.shape[1] // 2 + 1))
    return SimpleNamespace(
        sizes=SimpleNamespace(raw_height=data.shape[0], raw_width=data.shape[1]),
        raw_type=rawpy.RawType.Flat,
        raw_image_visible=data,
        raw_colors_visible=colours[: data.shape[0], : data.shape[1]],
        raw_pattern=np.array(pattern),
        color_desc=b"RGBG",
        black_level_per_channel=blacks,
        white_level=white,
    )


@pytest.mark.parametrize("shape", [(70, 26), (71, 27), (3, 3)])
def test_balanced_route_on_every_bayer_phase_equals_a_whole_frame_reference(tmp_path, shape):
    rng = np.random.default_rng(5)
    gains = {0: 0.55, 1: 1.0, 2: 0.8, 3: 0.97}  # R, G, B, second G: a grey scene's levels
    for pattern in ([[0, 1], [3, 2]], [[1, 0], [2, 3]], [[3, 2], [0, 1]], [[2, 3], [1, 0]]):
        blacks = [64, 70, 58, 66]
        colours = np.tile(np.array(pattern), (shape[0] // 2 + 1, shape[1] // 2 + 1))
        colours = colours[: shape[0], : shape[1]]
        scene = rng.uniform(0.2, 1.0, shape)
        level = np.vectorize(gains.get)(colours)
        black = np.asarray(blacks, float)[colours]
        data = np.round(black + scene * level * (4000 - black)).astype(np.uint16)
        data[0, 0] = data[1, 2] = 4095  # above the white level: clipped to 1
        data[1, 1] = data[2, 0] = 0  # below black (read noise): clipped to 0
        fake = _fake_raw(data, pattern, blacks, white=4000)
        norm = np.clip((data - black) / (4000 - black), 0, 1)
        paper = {}
        for dy in (0, 1):
            for dx in (0, 1):
                sample = data[dy::8, dx::8].astype(float)
                lo = blacks[colours[dy, dx]]
                paper[(dy, dx)] = np.clip((np.quantile(sample, 0.9) - lo) / (4000 - lo), 0, 1)
        ref = min(paper.values())
        balanced = norm.copy()
        for (dy, dx), value in paper.items():
            # 3 x 3: one photosite per position, one of them below black: no paper level.
            balanced[dy::2, dx::2] *= ref / value if ref > 0.02 else 1.0
        k = [0.25, 0.5, 0.25]
        want = correlate1d(
            correlate1d(balanced, k, axis=1, mode="mirror"), k, axis=0, mode="mirror"
        )
        found = _bayer.balanced_grey(fake, tmp_path / "fake.dng")
        assert found.dtype == np.float32 and found.shape == data.shape
        np.testing.assert_allclose(found, want, rtol=0, atol=2e-6)
        assert 0.0 <= found.min() and found.max() <= 1.0


@pytest.mark.parametrize(
    ("name", "shape"),
    [("RAW_CANON_D30_SRGB.CRW", (1448, 2176)), ("RAW_KODAK_DC50.KDC", (512, 768)),
     ("imageio_Blackmagic.dng", (2176, 4128))],
)  # fmt: skip
def test_real_raw_balanced_route_stays_in_range_and_follows_the_linear_grey(
    shared_data, name, shape
):
    # The Blackmagic DNG holds 8704 photosites below black: unclipped, they read < 0.
    path = shared_data / "raw" / name
    assert path.is_file(), f"{path} is missing from the shared data"
    balanced = read_frame(path, "balanced")
    assert_frame(balanced, shape)
    linear = read_frame(path, "linear")
    # Colour photographs, not grey prints: the two greys differ in weights, not content
    # (correlation 0.995 to 0.999 measured).
    r = np.corrcoef(balanced[1:-1, 1:-1].ravel(), linear[1:-1, 1:-1].ravel())[0, 1]
    assert r > 0.99


def test_a_nearly_black_frame_is_filtered_without_balancing(tmp_path):
    data = np.full((8, 8), 65, np.uint16)  # 1/4031 above black: the quantiles are noise
    data[::2, ::2] = 66
    fake = _fake_raw(data, [[0, 1], [3, 2]], [64] * 4)
    found = _bayer.balanced_grey(fake, tmp_path / "dark.dng")
    assert np.isfinite(found).all() and found.max() < 1e-3


@pytest.fixture(scope="module")
def sharp_translation(tmp_path_factory):
    """A sharp print (0.5 px of blur, no texture) moved 0 to 2 px, as generated DNGs."""
    spec = synth.PaperSpec(shape=(360, 420), res_px_per_mm=24.0, dot_mm=0.25, n_rows=8,
                           n_cols=10, blur_px=0.5, texture=0.0, seed=5)  # fmt: skip
    motions = [synth.Motion(np.eye(2), np.array([f, 0.8 * f])) for f in np.linspace(0, 2, 6)]
    seq = synth.make_sequence(spec, motions)
    folder = tmp_path_factory.mktemp("sharp")
    paths = [folder / f"IMG_{i}.dng" for i in range(len(seq.frames))]
    for path, frame in zip(paths, seq.frames, strict=True):
        synth_raw.write_dng(path, frame)  # RGGB, channel gains 0.6, 1, 0.8
    return seq, paths


@pytest.mark.parametrize(
    ("route", "low", "high"), [("mosaic", 0.008, 1.0), ("balanced", 0.0, 0.002)]
)
def test_sharp_dots_lock_onto_the_mosaic_pattern_but_not_onto_the_balanced_route(
    sharp_translation, route, low, high
):
    seq, paths = sharp_translation
    truth = seq.true_positions
    corners = np.array([truth[0, 0, 0], truth[0, 0, -1], truth[0, -1, -1], truth[0, -1, 0]])
    a = analyze([read_frame(p, route) for p in paths], corners, Parameters())
    error = np.abs((a.positions - a.positions[0]) - (truth - truth[0]))[1:]
    # Measured here: mosaic (and linear) 0.0149 px, balanced 0.0005 px.
    assert low < np.nanmax(error) < high
