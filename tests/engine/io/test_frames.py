"""Tests of engine.frames: files to float32 grey frames, folders to lazy frame sequences."""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import napari_paperstrain.engine.io._decode as _decode
from _frames import assert_frame, assert_one_line
from _fuzz import read_or_frame_error
from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import GREY_WEIGHTS, list_frames, open_sequence, read_frame

RNG_SEED = 20240611
W = np.array(GREY_WEIGHTS)


def _rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


def _smooth(shape: tuple[int, ...]) -> np.ndarray:
    """A smooth float image in [0.1, 0.9] that JPEG compresses with little error."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    base = 0.5 + 0.4 * np.sin(rows / 9.0) * np.cos(cols / 13.0)
    if len(shape) == 2:
        return base
    return np.stack([np.roll(base, 5 * c, axis=1) for c in range(shape[2])], axis=-1)


def _expected_grey(arr: np.ndarray, full_scale: float) -> np.ndarray:
    values = arr.astype(np.float64) / full_scale
    return values if values.ndim == 2 else values[..., :3] @ W


def _write_png16_colour(path: Path, rgb: np.ndarray) -> None:
    """A 16-bit RGB PNG written by hand: Pillow cannot write one."""
    rows = b"".join(b"\0" + row.astype(">u2").tobytes() for row in rgb)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    header = struct.pack(">IIBBBBB", rgb.shape[1], rgb.shape[0], 16, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b"")
    )


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("channels", [None, 3, 4])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_tiff_integer_round_trip_is_exact(tmp_path, dtype, channels):
    shape = (23, 31) if channels is None else (23, 31, channels)
    arr = _rng().integers(0, np.iinfo(dtype).max, shape, endpoint=True, dtype=dtype)
    path = tmp_path / "frame.tif"
    tifffile.imwrite(path, arr, photometric="minisblack" if channels is None else "rgb")
    frame = read_frame(path)
    assert_frame(frame, (23, 31))
    # float32 rounding only: far below one 16-bit step (1.5e-5)
    np.testing.assert_allclose(frame, _expected_grey(arr, np.iinfo(dtype).max), rtol=0, atol=1e-6)
    if channels is None and dtype == np.uint16:
        assert np.array_equal(np.round(frame * 65535).astype(np.uint16), arr)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_tiff_float_round_trip(tmp_path, dtype):
    arr = _rng().random((17, 19)).astype(dtype)
    tifffile.imwrite(tmp_path / "f.tiff", arr)
    frame = read_frame(tmp_path / "f.tiff")
    assert_frame(frame, (17, 19))
    np.testing.assert_allclose(frame, arr, rtol=0, atol=1e-7)


def test_tiff_variants_planar_deflate_palette_miniswhite(tmp_path):
    rgb = _rng().integers(0, 65536, (3, 12, 14), dtype=np.uint16)  # samples first
    tifffile.imwrite(tmp_path / "planar.tif", rgb, photometric="rgb", planarconfig="separate")
    expected = _expected_grey(np.moveaxis(rgb, 0, -1), 65535)
    np.testing.assert_allclose(read_frame(tmp_path / "planar.tif"), expected, atol=1e-6)

    grey = _rng().integers(0, 65536, (12, 14), dtype=np.uint16)
    tifffile.imwrite(tmp_path / "deflate.tif", grey, compression="zlib")
    np.testing.assert_allclose(read_frame(tmp_path / "deflate.tif"), grey / 65535, atol=1e-6)

    index = _rng().integers(0, 256, (12, 14), dtype=np.uint8)
    colormap = np.stack([np.arange(256) * 257, np.arange(256) * 100, np.full(256, 7)])
    colormap = colormap.astype(np.uint16)
    tifffile.imwrite(tmp_path / "palette.tif", index, photometric="palette", colormap=colormap)
    expected = _expected_grey(np.moveaxis(colormap[:, index], 0, -1), 65535)
    np.testing.assert_allclose(read_frame(tmp_path / "palette.tif"), expected, atol=1e-6)

    tifffile.imwrite(tmp_path / "white.tif", grey, photometric="miniswhite")
    np.testing.assert_allclose(read_frame(tmp_path / "white.tif"), 1 - grey / 65535, atol=1e-6)


def test_a_tiff_stack_is_refused_and_a_thumbnail_page_is_not(tmp_path):
    stack = _rng().integers(0, 65536, (5, 12, 14), dtype=np.uint16)
    tifffile.imwrite(tmp_path / "stack.tif", stack)  # 5 pages of one size
    with pytest.raises(FrameError) as excinfo:
        read_frame(tmp_path / "stack.tif")
    assert_one_line(excinfo, "stack.tif")
    assert "stack.tif: holds 5 images of one size (a stack); save each frame" in str(excinfo.value)
    with tifffile.TiffWriter(tmp_path / "thumb.tif") as tif:
        tif.write(stack[0])
        tif.write(stack[0][::4, ::4])  # a preview page, as some cameras add
    np.testing.assert_allclose(read_frame(tmp_path / "thumb.tif"), stack[0] / 65535, atol=1e-6)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_lzw_tiff_falls_back_to_pillow(tmp_path, dtype):
    if _decode.HAVE_IMAGECODECS:
        pytest.skip("imagecodecs installed: tifffile decodes LZW itself")
    arr = _rng().integers(0, np.iinfo(dtype).max, (21, 18), endpoint=True, dtype=dtype)
    path = tmp_path / "lzw.tif"
    iio.imwrite(path, arr, plugin="pillow", extension=".tif", compression="tiff_lzw")
    with tifffile.TiffFile(path) as tif:
        assert tif.pages.first.compression == tifffile.COMPRESSION.LZW
    np.testing.assert_allclose(read_frame(path), arr / np.iinfo(dtype).max, rtol=0, atol=1e-6)


def test_compressed_16bit_colour_tiff_refuses_pillow_truncation(tmp_path):
    if _decode.HAVE_IMAGECODECS:
        pytest.skip("imagecodecs installed: tifffile decodes LZW itself")
    path = tmp_path / "lzw16.tif"
    tifffile.imwrite(path, _rng().integers(0, 65536, (8, 9, 3), dtype=np.uint16))
    with tifffile.TiffFile(path) as tif:  # relabel as LZW: the check happens before decoding
        offset = tif.pages.first.tags["Compression"].valueoffset
    data = bytearray(path.read_bytes())
    data[offset : offset + 2] = struct.pack("<H", 5)
    path.write_bytes(bytes(data))
    with pytest.raises(FrameError, match="imagecodecs") as exc:
        read_frame(path)
    assert_one_line(exc, "lzw16.tif")


@pytest.mark.parametrize("channels", [None, 3, 4])
def test_png_8bit_round_trip_is_exact(tmp_path, channels):
    shape = (15, 26) if channels is None else (15, 26, channels)
    arr = _rng().integers(0, 256, shape, dtype=np.uint8)
    iio.imwrite(tmp_path / "f.png", arr)
    frame = read_frame(tmp_path / "f.png")
    assert_frame(frame, (15, 26))
    np.testing.assert_allclose(frame, _expected_grey(arr, 255), rtol=0, atol=1e-6)


def test_png_16bit_grey_round_trip_is_exact(tmp_path):
    arr = _rng().integers(0, 65536, (15, 26), dtype=np.uint16)
    iio.imwrite(tmp_path / "f16.png", arr)
    frame = read_frame(tmp_path / "f16.png")
    assert_frame(frame, (15, 26))
    assert np.array_equal(np.round(frame * 65535).astype(np.uint16), arr)


def test_png_16bit_colour_is_refused_not_truncated(tmp_path):
    _write_png16_colour(tmp_path / "rgb16.png", _rng().integers(0, 65536, (6, 7, 3)))
    with pytest.raises(FrameError, match="16-bit colour") as exc:
        read_frame(tmp_path / "rgb16.png")
    assert_one_line(exc, "rgb16.png")


@pytest.mark.parametrize("channels", [None, 3])
def test_bmp_round_trip_is_exact(tmp_path, channels):
    shape = (14, 22) if channels is None else (14, 22, channels)
    arr = _rng().integers(0, 256, shape, dtype=np.uint8)
    iio.imwrite(tmp_path / "f.bmp", arr)
    np.testing.assert_allclose(read_frame(tmp_path / "f.bmp"), _expected_grey(arr, 255), atol=1e-6)


@pytest.mark.parametrize("channels", [None, 3])
def test_jpeg_round_trip_within_compression_error(tmp_path, channels):
    shape = (64, 80) if channels is None else (64, 80, channels)
    arr = np.round(_smooth(shape) * 255).astype(np.uint8)
    iio.imwrite(tmp_path / "f.JPG", arr, quality=95)
    frame = read_frame(tmp_path / "f.JPG")
    assert_frame(frame, (64, 80))
    error = np.abs(frame - _expected_grey(arr, 255))
    # quality 95 on a smooth image: about 1 grey level typical, a few at worst
    assert error.mean() < 1.5 / 255
    assert error.max() < 6 / 255


def test_content_not_extension_picks_the_reader(tmp_path):
    arr = _rng().integers(0, 256, (9, 11), dtype=np.uint8)
    iio.imwrite(tmp_path / "really_png.tif", arr, extension=".png")
    tifffile.imwrite(tmp_path / "really_tiff.png", arr)
    for name in ("really_png.tif", "really_tiff.png"):
        np.testing.assert_allclose(read_frame(tmp_path / name), arr / 255, atol=1e-6)


def test_integer_scaling_is_fixed_not_per_image(tmp_path):
    arr = np.full((10, 12), 1000, np.uint16)
    arr[3:5, 4:8] = 2000  # a dim image must stay dim: no min/max stretch
    tifffile.imwrite(tmp_path / "dim.tif", arr)
    frame = read_frame(tmp_path / "dim.tif")
    assert frame.max() == pytest.approx(2000 / 65535, abs=1e-7)
    assert frame.min() == pytest.approx(1000 / 65535, abs=1e-7)


def test_float_tiff_outside_unit_range_or_nan_is_refused(tmp_path):
    for name, arr in {
        "big.tif": np.linspace(0, 255, 30, dtype=np.float32).reshape(5, 6),
        "nan.tif": np.where(np.eye(5, 6) > 0, np.nan, 0.5).astype(np.float32),
    }.items():
        tifffile.imwrite(tmp_path / name, arr)
        with pytest.raises(FrameError, match="not \\[0, 1\\]") as exc:
            read_frame(tmp_path / name)
        assert_one_line(exc, name)


# ---------------------------------------------------------------------------- bad inputs


def test_bad_single_files_give_one_line_frame_errors(tmp_path):
    (tmp_path / "text.png").write_text("this is not a picture\nat all\n")
    (tmp_path / "text.CR2").write_text("not raw either")
    (tmp_path / "empty.jpg").write_bytes(b"")
    (tmp_path / "empty.tif").write_bytes(b"")
    (tmp_path / "frame.xyz").write_bytes(b"\0" * 64)
    iio.imwrite(tmp_path / "flat.png", np.full((8, 8), 200, np.uint8))
    (tmp_path / "folder.png").mkdir()
    cases = {
        "missing.png": "not found",
        "folder.png": "folder",
        "text.png": "not a readable image",
        "text.CR2": "RAW",
        "empty.jpg": "not a readable image",
        "empty.tif": "not a readable image",
        "frame.xyz": "unknown extension",
        "flat.png": "constant image",
    }
    for name, reason in cases.items():
        with pytest.raises(FrameError, match=reason) as exc:
            read_frame(tmp_path / name)
        assert_one_line(exc, name)
        assert exc.value.path == tmp_path / name


def test_unknown_raw_route_is_a_programming_error(tmp_path):
    with pytest.raises(ValueError, match="raw_route"):
        read_frame(tmp_path / "x.cr2", raw_route="ahd")  # type: ignore[arg-type]


def test_bad_sources_give_frame_errors(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    sidecars = tmp_path / "sidecars"
    sidecars.mkdir()
    for name in ("IMG_0001.xmp", "IMG_0001.THM", "notes.json", ".hidden.png"):
        (sidecars / name).write_bytes(b"x")
    (tmp_path / "a.png").write_bytes(b"x")
    for source, reason in [
        (empty, "holds no image or RAW files"),
        (sidecars, "holds no image or RAW files"),
        ([], "no frame files given"),
        ([tmp_path / "a.png", tmp_path / "gone.png"], "gone.png: file not found"),
        ([tmp_path / "a.png", empty], "empty: is a folder"),
        (tmp_path / "a.txt", "a.txt: file not found"),
    ]:
        with pytest.raises(FrameError, match=reason) as exc:
            list_frames(source)
        assert "\n" not in str(exc.value)


def test_raw_mixed_with_ordinary_images_is_refused(tmp_path):
    for name in ("IMG_0001.CR2", "IMG_0001.JPG", "IMG_0002.CR2", "IMG_0002.JPG"):
        (tmp_path / name).write_bytes(b"x")
    with pytest.raises(FrameError, match="2 camera RAW and 2 ordinary image files"):
        list_frames(tmp_path)
    with pytest.raises(FrameError, match="separate folders"):
        open_sequence([tmp_path / "IMG_0001.CR2", tmp_path / "IMG_0002.JPG"])


# ------------------------------------------------------------------------ fuzz (hypothesis)


def _seed_files() -> list[bytes]:
    rgb = _rng().integers(0, 256, (9, 7, 3), dtype=np.uint8)
    grey16 = _rng().integers(0, 65536, (9, 7), dtype=np.uint16)
    seeds = [iio.imwrite("<bytes>", rgb, extension=ext) for ext in (".png", ".jpg", ".bmp")]
    seeds.append(iio.imwrite("<bytes>", grey16, extension=".png"))
    for arr in (rgb, grey16):
        buffer = io.BytesIO()
        tifffile.imwrite(buffer, arr)
        seeds.append(buffer.getvalue())
    return seeds


SEED_FILES = _seed_files()


@st.composite
def damaged_files(draw: st.DrawFn) -> bytes:
    how = draw(st.sampled_from(["random", "truncated", "mutated"]))
    if how == "random":
        return draw(st.binary(max_size=600))
    data = bytearray(draw(st.sampled_from(SEED_FILES)))
    if how == "truncated":
        return bytes(data[: draw(st.integers(0, len(data) - 1))])
    index = st.integers(0, min(len(data), 256) - 1)  # headers hold the fragile parts
    for i, value in draw(st.lists(st.tuples(index, st.integers(0, 255)), min_size=1, max_size=8)):
        data[i] = value
    return bytes(data)


@settings(
    max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(suffix=st.sampled_from([".png", ".tif", ".cr2", ".jpg", ".bmp"]), data=damaged_files())
def test_arbitrary_bytes_give_a_valid_frame_or_frame_error(tmp_path, suffix, data):
    path = tmp_path / f"x{suffix}"
    path.write_bytes(data)
    read_or_frame_error(path)
