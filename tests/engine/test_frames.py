"""Tests of engine.frames: files to float32 grey frames, folders to lazy frame sequences."""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path
from types import SimpleNamespace

import imageio.v3 as iio
import numpy as np
import pytest
import rawpy
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from napari_paperstrain.engine import frames
from napari_paperstrain.engine.frames import (
    GREY_WEIGHTS,
    FrameError,
    FrameSequence,
    list_frames,
    natural_sort_key,
    open_sequence,
    read_frame,
)

RNG_SEED = 20240611
W = np.array(GREY_WEIGHTS)
REAL_RAW = {  # file in ../shared/data/raw -> (rows, cols) of the linear route
    "RAW_CANON_D30_SRGB.CRW": (1448, 2176),
    "RAW_KODAK_DC50.KDC": (512, 768),
    "imageio_Blackmagic.dng": (2176, 4128),
}
BROKEN_RAW = ["CanonRaw.cr2", "CanonRaw.cr3", "CanonRaw.crw", "DNG.dng", "Nikon.nef"]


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


def _assert_frame(frame: np.ndarray, shape: tuple[int, int]) -> None:
    assert frame.dtype == np.float32
    assert frame.shape == shape
    assert np.isfinite(frame).all()
    assert 0.0 <= frame.min() < frame.max() <= 1.0


def _assert_one_line(exc: pytest.ExceptionInfo[FrameError], name: str) -> None:
    message = str(exc.value)
    assert "\n" not in message and "\r" not in message
    assert name in message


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
    _assert_frame(frame, (23, 31))
    # float32 rounding only: far below one 16-bit step (1.5e-5)
    np.testing.assert_allclose(frame, _expected_grey(arr, np.iinfo(dtype).max), rtol=0, atol=1e-6)
    if channels is None and dtype == np.uint16:
        assert np.array_equal(np.round(frame * 65535).astype(np.uint16), arr)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_tiff_float_round_trip(tmp_path, dtype):
    arr = _rng().random((17, 19)).astype(dtype)
    tifffile.imwrite(tmp_path / "f.tiff", arr)
    frame = read_frame(tmp_path / "f.tiff")
    _assert_frame(frame, (17, 19))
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


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_lzw_tiff_falls_back_to_pillow(tmp_path, dtype):
    if frames._HAVE_IMAGECODECS:
        pytest.skip("imagecodecs installed: tifffile decodes LZW itself")
    arr = _rng().integers(0, np.iinfo(dtype).max, (21, 18), endpoint=True, dtype=dtype)
    path = tmp_path / "lzw.tif"
    iio.imwrite(path, arr, plugin="pillow", extension=".tif", compression="tiff_lzw")
    with tifffile.TiffFile(path) as tif:
        assert tif.pages.first.compression == tifffile.COMPRESSION.LZW
    np.testing.assert_allclose(read_frame(path), arr / np.iinfo(dtype).max, rtol=0, atol=1e-6)


def test_compressed_16bit_colour_tiff_refuses_pillow_truncation(tmp_path):
    if frames._HAVE_IMAGECODECS:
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
    _assert_one_line(exc, "lzw16.tif")


@pytest.mark.parametrize("channels", [None, 3, 4])
def test_png_8bit_round_trip_is_exact(tmp_path, channels):
    shape = (15, 26) if channels is None else (15, 26, channels)
    arr = _rng().integers(0, 256, shape, dtype=np.uint8)
    iio.imwrite(tmp_path / "f.png", arr)
    frame = read_frame(tmp_path / "f.png")
    _assert_frame(frame, (15, 26))
    np.testing.assert_allclose(frame, _expected_grey(arr, 255), rtol=0, atol=1e-6)


def test_png_16bit_grey_round_trip_is_exact(tmp_path):
    arr = _rng().integers(0, 65536, (15, 26), dtype=np.uint16)
    iio.imwrite(tmp_path / "f16.png", arr)
    frame = read_frame(tmp_path / "f16.png")
    _assert_frame(frame, (15, 26))
    assert np.array_equal(np.round(frame * 65535).astype(np.uint16), arr)


def test_png_16bit_colour_is_refused_not_truncated(tmp_path):
    _write_png16_colour(tmp_path / "rgb16.png", _rng().integers(0, 65536, (6, 7, 3)))
    with pytest.raises(FrameError, match="16-bit colour") as exc:
        read_frame(tmp_path / "rgb16.png")
    _assert_one_line(exc, "rgb16.png")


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
    _assert_frame(frame, (64, 80))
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
        _assert_one_line(exc, name)


# ----------------------------------------------------------------------------- real RAW


@pytest.mark.parametrize(("name", "shape"), REAL_RAW.items())
def test_real_raw_decodes_deterministically(shared_data, name, shape):
    path = shared_data / "raw" / name
    first = read_frame(path)
    _assert_frame(first, shape)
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
    _assert_frame(binned, (REAL_RAW[name][0] // 2, REAL_RAW[name][1] // 2))
    np.testing.assert_allclose(binned, reference, rtol=0, atol=1e-5)
    # Both routes are linear with the same black/white levels and bilinear interpolation keeps
    # each channel's mean to ~1e-4, so the means agree; LibRaw's default per-image maximum
    # adjustment would shift the linear route by 0.1-0.4 % on these files.
    linear = read_frame(path)
    assert linear.mean(dtype=np.float64) == pytest.approx(binned.mean(dtype=np.float64), rel=5e-4)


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
    _assert_one_line(exc, name)


def test_every_file_in_raw_broken_gives_frame_error(shared_data):
    broken = sorted((shared_data / "raw" / "broken").iterdir())
    assert broken
    for path in broken:
        with pytest.raises(FrameError) as exc:
            read_frame(path)
        _assert_one_line(exc, path.name)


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
        _assert_one_line(exc, name)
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


# ------------------------------------------------------------------------------ ordering


def test_natural_sort_key():
    names = ["IMG_10.CR2", "img_9.cr2", "IMG_1.CR2", "IMG_0002.CR2", "IMG_2.CR2", "b", "A"]
    ordered = sorted(names, key=natural_sort_key)
    assert ordered == [
        "A",
        "b",
        "IMG_1.CR2",
        "IMG_0002.CR2",
        "IMG_2.CR2",
        "img_9.cr2",
        "IMG_10.CR2",
    ]
    assert natural_sort_key("IMG_0002.CR2") != natural_sort_key("IMG_2.CR2")
    assert natural_sort_key("x²1.png") < natural_sort_key("x²2.png")  # non-ASCII digit: text


def test_folder_listing_natural_order_skips_hidden_sidecars_and_subfolders(tmp_path):
    for name in (
        "IMG_10.png",
        "IMG_2.png",
        "img_9.PNG",
        "IMG_1.png",
        ".IMG_0.png",
        "._IMG_1.png",
        "IMG_1.xmp",
        "IMG_2.png.json",
        "notes.txt",
        "Thumbs.db",
    ):
        (tmp_path / name).write_bytes(b"not read")
    (tmp_path / "IMG_3.png").mkdir()
    names = [p.name for p in list_frames(tmp_path)]
    assert names == ["IMG_1.png", "IMG_2.png", "img_9.PNG", "IMG_10.png"]
    assert [p.name for p in list_frames([str(tmp_path)])] == names  # a folder in a list
    given_order = [tmp_path / "IMG_10.png", tmp_path / "IMG_1.png"]
    assert list_frames(given_order) == given_order
    assert list_frames(str(tmp_path / "IMG_2.png")) == [tmp_path / "IMG_2.png"]


# ---------------------------------------------------------------------------- sequences


def _write_pngs(folder: Path, count: int, shape: tuple[int, int] = (6, 8)) -> list[Path]:
    paths = []
    for k in range(count):
        arr = np.zeros(shape, np.uint8)
        arr.flat[k % arr.size] = 255  # frames differ, so cached vs re-read is visible
        paths.append(folder / f"frame_{k}.png")
        iio.imwrite(paths[-1], arr)
    return paths


def test_sequence_is_lazy_and_caches_one_frame(tmp_path, monkeypatch):
    paths = _write_pngs(tmp_path, 50)
    calls: list[Path] = []
    real_read = frames.read_frame

    def spy(path, raw_route="linear"):
        calls.append(Path(path))
        return real_read(path, raw_route)

    monkeypatch.setattr(frames, "read_frame", spy)
    seq = open_sequence(tmp_path)
    assert len(seq) == 50 and seq.paths == tuple(paths)
    assert "50 frames" in repr(seq) and "unknown" in repr(seq)
    assert calls == []  # nothing read at construction, len, paths or repr

    assert seq.frame_shape == (6, 8)
    assert calls == [paths[0]]
    assert seq[0][0, 0] == 1.0  # frame 0 served from the cache
    assert calls == [paths[0]]
    frame = seq[-1]
    assert frame.flat[49 % 48] == 1.0 and frame.sum() == 1.0
    assert calls == [paths[0], paths[49]]
    seq[-1]
    assert len(calls) == 2
    seq[0]  # only the last frame is kept: frame 0 must be read again
    assert calls[-1] == paths[0] and len(calls) == 3
    with pytest.raises(ValueError, match="read-only"):
        seq[0][0, 0] = 0.5
    assert len(list(seq)) == 50


def test_sequence_of_unreadable_files_fails_only_when_read(tmp_path):
    for k in range(50):
        (tmp_path / f"junk_{k}.png").write_text("not an image")
    seq = open_sequence(tmp_path)  # no file is opened yet
    assert len(seq) == 50
    with pytest.raises(FrameError, match=r"junk_0\.png"):
        seq[0]


def test_sequence_indexing_and_slices(tmp_path):
    paths = _write_pngs(tmp_path, 5)
    seq = FrameSequence(paths)
    assert np.array_equal(seq[-2], seq[3])
    with pytest.raises(IndexError):
        seq[5]
    with pytest.raises(IndexError):
        seq[-6]
    part = seq[1:4]
    assert isinstance(part, FrameSequence) and part.paths == tuple(paths[1:4])
    assert part.frame_shape == (6, 8)
    assert np.array_equal(part[0], read_frame(paths[1]))
    assert seq[::-1].paths == tuple(reversed(paths))
    assert len(seq[5:]) == 0 and "0 frames" in repr(seq[5:])
    with pytest.raises(FrameError, match="empty"):
        _ = FrameSequence([]).frame_shape
    assert seq[np.int64(2)].shape == (6, 8)


def test_sequence_of_mixed_frame_sizes_fails_on_the_odd_frame(tmp_path):
    paths = _write_pngs(tmp_path, 3)
    odd = tmp_path / "frame_1.png"
    iio.imwrite(odd, _rng().integers(0, 256, (7, 8), dtype=np.uint8))
    seq = open_sequence(paths)
    with pytest.raises(FrameError) as exc:
        seq[1]  # read before frame 0: frame 0 is still the reference
    _assert_one_line(exc, "frame_1.png")
    assert "7 x 8" in str(exc.value) and "frame_0.png is 6 x 8" in str(exc.value)
    assert seq[2].shape == (6, 8)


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
    try:
        frame = read_frame(path)
    except FrameError as exc:
        assert "\n" not in str(exc) and path.name in str(exc)
    else:
        assert frame.dtype == np.float32 and frame.ndim == 2
        assert np.isfinite(frame).all() and 0.0 <= frame.min() <= frame.max() <= 1.0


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
        frames._check_raw_data(_fake_raw(data), path)
    data[:, :20] = 900
    frames._check_raw_data(_fake_raw(data), path)  # a dark but real-looking frame passes
    with pytest.raises(FrameError, match="black level 8864 >= white level 4095"):
        frames._check_raw_data(_fake_raw(data, black=8864), path)
    with pytest.raises(FrameError, match="is only 4 kB for a 1024 x 1024 sensor"):
        frames._check_raw_data(_fake_raw(np.ones((1024, 1024), np.uint16)), path)


def test_bayer2x2_route_refuses_non_bayer_sensors(tmp_path):
    fake = _fake_raw(np.ones((8, 8), np.uint16))
    fake.raw_type, fake.color_desc, fake.raw_pattern = rawpy.RawType.Stack, b"RGBG", None
    with pytest.raises(FrameError, match="needs a 2x2 RGB Bayer sensor"):
        frames._bin_bayer(fake, tmp_path / "xtrans.raf")
