"""Frames whose headers declare more pixels than a camera takes are refused before decoding."""

from __future__ import annotations

import struct
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
import tifffile

from _frames import assert_one_line
from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import MAX_FRAME_PIXELS, read_frame


def _zeros_deflated(n: int, chunk: int = 1 << 23) -> bytes:
    """A zlib stream of ``n`` zero bytes, built without holding them: after a full flush
    the deflater forgets what it saw, so every further chunk compresses alike."""
    c = zlib.compressobj(9)
    first = c.compress(bytes(chunk)) + c.flush(zlib.Z_FULL_FLUSH)
    same = c.compress(bytes(chunk)) + c.flush(zlib.Z_FULL_FLUSH)
    k, rest = divmod(n, chunk)
    tail = c.compress(bytes(rest)) + c.flush(zlib.Z_FULL_FLUSH)
    adler = 1
    for _ in range(k):
        adler = zlib.adler32(bytes(chunk), adler)
    adler = zlib.adler32(bytes(rest), adler)
    final = b"\x01\x00\x00\xff\xff"  # an empty final stored block, then the checksum
    return first + same * (k - 1) + tail + final + struct.pack(">I", adler)


def _deflate_tiff_declaring(path: Path, rows: int, cols: int) -> Path:
    """A deflate TIFF of ``rows x cols`` zero pixels in one strip (~1 kB per MP)."""
    tifffile.imwrite(path, np.zeros((16, 16), np.uint8), compression="zlib")
    strip = _zeros_deflated(rows * cols)
    offset = path.stat().st_size
    with open(path, "ab") as f:
        f.write(strip)
    with tifffile.TiffFile(path, mode="r+b") as tif:
        tags = tif.pages.first.tags
        tags["ImageWidth"].overwrite(cols)
        tags["ImageLength"].overwrite(rows)
        tags["RowsPerStrip"].overwrite(rows)
        tags["StripOffsets"].overwrite((offset,))
        tags["StripByteCounts"].overwrite((len(strip),))
    return path


def _png_declaring(path: Path, rows: int, cols: int) -> Path:
    """A PNG whose IHDR declares ``rows x cols`` grey pixels, with one row of data."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", cols, rows, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\0" * (cols + 1))
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")
    )
    return path


def test_a_deflate_tiff_declaring_900_mp_is_one_line_before_decoding(tmp_path):
    # The file is 0.88 MB (deflate's limit, ~1030:1); decoding it would take 0.9 GB of
    # pixels, then 3.6 GB as float32.
    path = _deflate_tiff_declaring(tmp_path / "bomb.tif", 30000, 30000)
    assert path.stat().st_size < 1_000_000
    with pytest.raises(FrameError) as exc:
        read_frame(path)
    assert_one_line(exc, "bomb.tif")
    assert "declares 30000 x 30000 px (900 MP), more than the 250 MP" in str(exc.value)


def test_a_png_declaring_more_than_pillow_reads_is_one_line(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no two-line Python warning either
        with pytest.raises(FrameError) as exc:
            read_frame(_png_declaring(tmp_path / "bomb.png", 30000, 30000))
        assert_one_line(exc, "bomb.png")
        assert "declares more than the 179 MP Pillow reads" in str(exc.value)
        # 100 MP: within the limits, but above Pillow's warning (89 MP): no warning, and
        # the truncated data give the reader's own one line.
        with pytest.raises(FrameError) as exc:
            read_frame(_png_declaring(tmp_path / "big.png", 10000, 10000))
        assert_one_line(exc, "big.png")
        assert "MP" not in str(exc.value)


def test_a_frame_larger_than_free_memory_is_refused(tmp_path, monkeypatch):
    import napari_paperstrain.engine.io._decode as decode

    path = tmp_path / "frame.tif"
    tifffile.imwrite(path, np.linspace(0, 1, 64 * 64).reshape(64, 64).astype(np.float32))
    assert read_frame(path).shape == (64, 64)
    assert 64 * 64 < MAX_FRAME_PIXELS
    monkeypatch.setattr(decode, "_available_memory", lambda: 10_000)  # 10 kB free
    with pytest.raises(FrameError, match=r"frame\.tif: 64 x 64 px need 0\.0 GB .* free"):
        read_frame(path)
