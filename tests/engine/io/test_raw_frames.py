"""Camera RAW frames: the real files of ../shared/data/raw, broken ones, and LibRaw checks."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import rawpy

import napari_paperstrain.engine.io._bayer as _bayer
import napari_paperstrain.engine.io._decode as _decode
import napari_paperstrain.engine.io._frames as frames
from _frames import assert_frame, assert_one_line
from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import GREY_WEIGHTS, read_frame

W = np.array(GREY_WEIGHTS)
REAL_RAW = {  # file in ../shared/data/raw -> (rows, cols) of the linear route
    "RAW_CANON_D30_SRGB.CRW": (1448, 2176),
    "RAW_KODAK_DC50.KDC": (512, 768),
    "imageio_Blackmagic.dng": (2176, 4128),
}
BROKEN_RAW = ["CanonRaw.cr2", "CanonRaw.cr3", "CanonRaw.crw", "DNG.dng", "Nikon.nef"]


# ----------------------------------------------------------------------------- real RAW


@pytest.mark.parametrize(("name", "shape"), REAL_RAW.items())
def test_real_raw_decodes_deterministically(shared_data, name, shape):
    path = shared_data / "raw" / name
    first = read_frame(path)
    assert_frame(first, shape)
    assert first.std() > 0.01  # a real photograph, not a flat frame
    assert np.array_equal(first, read_frame(path))


@pytest.mark.parametrize("name", REAL_RAW)
def test_real_raw_bayer2x2_route_matches_reference_and_linear_route(shared_data, name):
    path = shared_data / "raw" / name
    with rawpy.imread(str(path)) as raw:  # independent reshape-and-sum reference
        data = raw.raw_image_visible.astype(np.float64)
        colours = raw.raw_colors_visible.copy()
        black = np.asarray(raw.black_level_per_channel, np.float64)[colours]
        white, desc = float(raw.white_level), raw.color_desc.decode()
    weight_of = {"R": W[0], "G": W[1] / 2, "B": W[2]}
    weights = np.vectorize(lambda c: weight_of[desc[c]])(colours)
    m, n = data.shape[0] // 2 * 2, data.shape[1] // 2 * 2
    weighted = (np.clip((data - black) / (white - black), 0, 1) * weights)[:m, :n]
    reference = weighted.reshape(m // 2, 2, n // 2, 2).sum(axis=(1, 3))

    binned = read_frame(path, raw_route="bayer2x2")
    assert_frame(binned, (REAL_RAW[name][0] // 2, REAL_RAW[name][1] // 2))
    np.testing.assert_allclose(binned, reference, rtol=0, atol=1e-5)
    # Both routes are linear with the same black/white levels and bilinear interpolation keeps
    # each channel's mean to ~1e-4, so the means agree; LibRaw's default per-image maximum
    # adjustment would shift the linear route by 0.1-0.4 % on these files.
    linear = read_frame(path)
    assert linear.mean(dtype=np.float64) == pytest.approx(binned.mean(dtype=np.float64), rel=5e-4)


@pytest.mark.parametrize("name", REAL_RAW)
def test_real_raw_mosaic_route_equals_the_linear_route(shared_data, name):
    """The mosaic route is LibRaw's bilinear demosaic and the grey weights in one filter."""
    path = shared_data / "raw" / name
    mosaic = read_frame(path, raw_route="mosaic")
    linear = read_frame(path)
    assert_frame(mosaic, REAL_RAW[name])
    inner = np.abs(mosaic - linear)[1:-1, 1:-1]
    # LibRaw rounds each channel to 16 bits twice (scaling, interpolation): <= 3 / 65535.
    assert inner.max() <= 5e-5
    # The outermost rows and columns: LibRaw averages the neighbours it has, we mirror.
    assert np.abs(mosaic - linear).max() <= 0.05


@pytest.mark.parametrize("shape", [(20, 26), (21, 27), (3, 2)])
def test_mosaic_route_on_every_bayer_phase_equals_demosaic_then_grey(tmp_path, shape):
    """An independent reference: bilinear per channel (scipy), then the grey weights."""
    from scipy.ndimage import convolve

    rng = np.random.default_rng(11)
    data = rng.integers(0, 4096, shape).astype(np.uint16)
    data[0, 0], data[-1, -1] = 0, 4095  # clipped below black and at white
    for pattern in ([[0, 1], [3, 2]], [[1, 0], [2, 3]], [[3, 2], [0, 1]], [[2, 3], [1, 0]]):
        colours = np.tile(np.array(pattern), (11, 14))[: shape[0], : shape[1]]
        fake = _fake_raw(data, black=64)
        fake.raw_colors_visible, fake.raw_pattern = colours, np.array(pattern)
        fake.color_desc = b"RGBG"
        fake.black_level_per_channel = [64, 70, 58, 66]
        desc = "RGBG"
        levels = np.asarray(fake.black_level_per_channel, float)[colours]
        norm = np.clip((data - levels) / (4095 - levels), 0, 1)
        padded = np.pad(norm, 1, mode="reflect")
        grey = np.zeros(data.shape)
        for name, w in zip("RGB", W, strict=True):
            mask = np.pad(np.isin(colours, [i for i, c in enumerate(desc) if c == name]), 1,
                          mode="reflect").astype(float)  # fmt: skip
            kernel = np.array([[1.0, 2, 1], [2, 4, 2], [1, 2, 1]])
            total = convolve(padded * mask, kernel, mode="constant")[1:-1, 1:-1]
            count = convolve(mask, kernel, mode="constant")[1:-1, 1:-1]
            own = np.isin(colours, [i for i, c in enumerate(desc) if c == name])
            grey += w * np.where(own, norm, total / count)
        found = _bayer.mosaic_grey(fake, tmp_path / "fake.dng")
        assert found.dtype == np.float32 and found.shape == data.shape
        np.testing.assert_allclose(found, grey, rtol=0, atol=2e-6)


def test_sequence_route_takes_balanced_only_where_mosaic_equals_linear(shared_data, monkeypatch):
    path = shared_data / "raw" / "imageio_Blackmagic.dng"
    route, frame = frames.sequence_route([path])
    assert route == "balanced"
    np.testing.assert_array_equal(frame, read_frame(path, "balanced"))
    seq = frames.FrameSequence([path, path])
    assert seq.raw_route == "auto"
    np.testing.assert_array_equal(seq[1], frame)
    assert seq.raw_route == "balanced" and seq[1:].raw_route == "balanced"
    # A camera whose frames the mosaic would not reproduce (here: no tolerance at all)
    # keeps LibRaw's demosaic.
    monkeypatch.setattr(frames, "MOSAIC_TOLERANCE", 0.0)
    route, frame = frames.sequence_route([path])
    assert route == "linear"
    np.testing.assert_array_equal(frame, read_frame(path))


def test_sequence_route_unpacks_the_first_file_once(shared_data, monkeypatch):
    """Both routes of the check come from one LibRaw object: one open, one unpack."""
    path = shared_data / "raw" / "imageio_Blackmagic.dng"
    opened = []

    def counting_imread(name, *args, **kwargs):
        opened.append(name)
        return real_imread(name, *args, **kwargs)

    real_imread = rawpy.imread
    monkeypatch.setattr(rawpy, "imread", counting_imread)
    route, frame = frames.sequence_route([path])
    assert len(opened) == 1
    monkeypatch.undo()
    np.testing.assert_array_equal(frame, read_frame(path, route))


def test_sequence_route_of_a_sensor_the_mosaic_refuses_is_linear(shared_data, monkeypatch):
    """An X-Trans or Foveon file: the mosaic route's one-line refusal means linear."""
    path = shared_data / "raw" / "RAW_CANON_D30_SRGB.CRW"

    def not_bayer(raw, where, route):
        raise FrameError(f"{where.name}: raw_route={route!r} needs a 2x2 RGB Bayer sensor")

    monkeypatch.setattr(_bayer, "_bayer_sites", not_bayer)
    route, frame = frames.sequence_route([path])
    assert route == "linear"
    np.testing.assert_array_equal(frame, read_frame(path))
    seq = frames.open_sequence([path])
    seq[0]
    assert seq.raw_route == "linear"


def test_sequence_route_of_ordinary_images_is_linear(tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "a.tif", np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8))
    route, frame = frames.sequence_route([tmp_path / "a.tif"])
    assert route == "linear" and frame.shape == (8, 8)


def test_raw_extension_is_case_insensitive(shared_data, tmp_path):
    real = shared_data / "raw" / "RAW_KODAK_DC50.KDC"
    (tmp_path / "lower.kdc").symlink_to(real)
    (tmp_path / "Mixed.Kdc").symlink_to(real)
    expected = read_frame(real)
    for name in ("lower.kdc", "Mixed.Kdc"):
        assert np.array_equal(read_frame(tmp_path / name), expected)


@pytest.mark.parametrize("raw_route", frames.RAW_ROUTES)
@pytest.mark.parametrize("name", BROKEN_RAW)
def test_broken_raw_gives_one_line_frame_error(shared_data, name, raw_route):
    path = shared_data / "raw" / "broken" / name
    if not path.exists():
        pytest.skip(f"{path} not found")
    with pytest.raises(FrameError) as exc:
        read_frame(path, raw_route=raw_route)
    assert_one_line(exc, name)


def test_every_file_in_raw_broken_gives_frame_error(shared_data):
    broken = sorted((shared_data / "raw" / "broken").iterdir())
    assert broken
    for path in broken:
        with pytest.raises(FrameError) as exc:
            read_frame(path)
        assert_one_line(exc, path.name)


# ------------------------------------------------------------------- LibRaw data checks


def _fake_raw(data: np.ndarray, black: int = 64, white: int = 4095) -> SimpleNamespace:
    return SimpleNamespace(
        sizes=SimpleNamespace(raw_height=data.shape[0], raw_width=data.shape[1]),
        raw_type=rawpy.RawType.Flat,
        raw_image_visible=data,
        black_level_per_channel=[black] * 4,
        white_level=white,
    )


def test_raw_data_checks_catch_empty_pixels_and_bad_levels(tmp_path):
    # A stripped RAW (e.g. raw/broken/DNG.dng) leaves LibRaw decoding uninitialised memory:
    # mostly zeros in a fresh process, stray or earlier data later on. The file-size check
    # catches those files; these checks are the second line, tested on fake LibRaw objects.
    path = tmp_path / "fake.dng"
    path.write_bytes(b"\0" * 4096)  # 0.25 byte per photosite: passes the size check
    data = np.zeros((128, 128), np.uint16)
    data[:10, :10] = 900  # under 1 % of the photosites are non-zero
    with pytest.raises(FrameError, match="99 % of its photosites are 0"):
        _decode.check_raw_data(_fake_raw(data), path)
    data[:, :20] = 900
    _decode.check_raw_data(_fake_raw(data), path)  # a dark but real-looking frame passes
    with pytest.raises(FrameError, match="black level 8864 >= white level 4095"):
        _decode.check_raw_data(_fake_raw(data, black=8864), path)
    with pytest.raises(FrameError, match="is only 4 kB for a 1024 x 1024 sensor"):
        _decode.check_raw_data(_fake_raw(np.ones((1024, 1024), np.uint16)), path)


def test_bayer2x2_route_refuses_non_bayer_sensors(tmp_path):
    fake = _fake_raw(np.ones((8, 8), np.uint16))
    fake.raw_type, fake.color_desc, fake.raw_pattern = rawpy.RawType.Stack, b"RGBG", None
    with pytest.raises(FrameError, match="needs a 2x2 RGB Bayer sensor"):
        _bayer.bin_bayer(fake, tmp_path / "xtrans.raf")
    with pytest.raises(FrameError, match="raw_route='mosaic' needs a 2x2 RGB Bayer sensor"):
        _bayer.mosaic_grey(fake, tmp_path / "xtrans.raf")


@pytest.mark.parametrize("shape", [(3, 3), (5, 7), (600, 9), (257, 4), (258, 5)])
def test_route_check_difference_is_the_whole_inner_maximum(shape):
    """The blockwise comparison sees every inner pixel and ignores the outermost ones."""
    rng = np.random.default_rng(11)
    a, b = rng.random(shape, dtype=np.float32), rng.random(shape, dtype=np.float32)
    want = float(np.abs(a[1:-1, 1:-1] - b[1:-1, 1:-1]).max())
    for rows in (1, 7, 256):
        assert frames._inner_difference(a, b, rows) == want
    a[0, :] = a[-1, :] = a[:, 0] = a[:, -1] = 10.0  # the border may differ freely
    assert frames._inner_difference(a, b) == want
