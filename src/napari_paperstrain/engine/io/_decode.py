"""File bytes to grey pixels for :mod:`._frames`: ordinary images, camera RAW, frame errors.

Every frame goes through the same fixed processing (the rules for ordinary images are
in :mod:`._frames`): nothing depends on a frame's content.

Camera RAW (rawpy / LibRaw), route ``"linear"`` (the default of single files)
    ``postprocess(demosaic_algorithm=LINEAR, output_color=raw, gamma=(1, 1), no_auto_bright=True,
    adjust_maximum_thr=0, user_wb=[1, 1, 1, 1], user_flip=0, output_bps=16)``, then /65535 and
    the grey weights above on the camera's own linear RGB. Each photosite keeps
    ``(raw - black) / (white - black)`` with the levels from the file's metadata: linear in
    exposure and identical for every frame. ``adjust_maximum_thr=0`` matters: LibRaw's default
    rescales each image by its own brightest pixel. Bilinear demosaicing is one fixed linear
    filter: unlike AHD/DCB/AAHD it makes no per-pixel direction choice that could pull a dot's
    edge one way, or change as the dot moves between frames, and it does not sharpen. Camera
    white balance is not used (auto-WB changes it from frame to frame), nor the orientation
    flag (a camera looking down at a specimen may flip it mid-test). The shape is LibRaw's
    visible area, e.g. 1448 x 2176 for the Canon EOS D30. A RAW file far smaller than its
    sensor needs, or with over 99 % zero photosites, raises FrameError: LibRaw would otherwise
    'decode' the missing data from uninitialised memory (seen with a stripped DNG).

Camera RAW, routes ``"mosaic"``, ``"balanced"`` (sequences' ``"auto"``) and ``"bayer2x2"``
    Grey straight from the Bayer photosites, with no RGB image (:mod:`._bayer`):
    ``"mosaic"`` is the ``"linear"`` route's bilinear interpolation and grey weights as one
    3x3 filter on the mosaic (the same frame to LibRaw's 16-bit rounding, 2.5e-5, except
    the outermost row and column; several times faster to read); ``"balanced"`` scales
    the photosites to one paper level and applies one 3x3 binomial filter everywhere, so
    that no 2-px pattern of the colour filter is left for sharp dots to lock onto (as
    fast as ``"mosaic"``); ``"bayer2x2"`` one pixel per quad at half resolution. Bayer
    sensors only (not X-Trans or Foveon).

Speed: LibRaw releases the GIL while it unpacks and demosaics, so :func:`.io.prefetch`
decodes the next frame in a thread while the current one is analysed (threads, never
``fork``: LibRaw's OpenMP deadlocks in a forked child). The RGB-to-grey step runs on
blocks of rows that stay in the core's cache, several times faster than whole-frame
array passes, with the same float32 arithmetic.

LibRaw's own messages: for some damaged files (e.g. truncated ones) LibRaw prints a line of
its own (``...: Unexpected end of file``) straight to the process's file descriptor 2,
before rawpy raises. Our :class:`FrameError` already says what is wrong and what to do, so
every rawpy call runs with fd 2 pointed at the null device (:func:`libraw_quiet`). The
redirection is process-wide: :data:`STDERR_LOCK` is held while it lasts, and a message that
must not be lost while a frame decodes in the prefetch thread (the CLI's one-line error) is
written under that lock.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import struct
import sys
import threading
import warnings
import zlib
from collections.abc import Iterator
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import rawpy
import tifffile

from napari_paperstrain.engine._errors import FrameError
from napari_paperstrain.engine.io._bayer import balanced_grey, bin_bayer, mosaic_grey
from napari_paperstrain.engine.io._frame_error import GREY_WEIGHTS, frame_error

__all__ = ["GREY_WEIGHTS", "MAX_FRAME_PIXELS", "STDERR_LOCK", "libraw_quiet"]

# What decoders raise on damaged files (Pillow uses SyntaxError and EOFError internally);
# tifffile also lets these out on malformed headers or odd bit depths (found by fuzzing).
_DECODE_ERRORS = (OSError, ValueError, EOFError, SyntaxError, struct.error, zlib.error)
# RAW encodings spend about a bit or more per photosite, even on dark frames; a file with under
# 0.16 bit (0.02 byte) per photosite has lost its image data (e.g. a thumbnail-only copy).
_MIN_RAW_BYTES_PER_PHOTOSITE = 0.02
_TIFF_ERRORS = (*_DECODE_ERRORS, IndexError, KeyError, TypeError, NotImplementedError)
# tifffile decodes these compressions itself; the others need the optional imagecodecs.
_TIFF_NATIVE = {1, 8, 32946, 34925}  # none, adobe deflate, deflate, lzma
_TIFF_PHOTOMETRICS = {0, 1, 2, 3}  # min-is-white, min-is-black, RGB, palette; YCbCr: JPEG only
HAVE_IMAGECODECS = importlib.util.find_spec("imagecodecs") is not None
#: The most pixels a frame may declare: 250 MP, above any camera's still frame (151 MP
#: medium format), far below what a corrupt or crafted header claims (a 58 kB deflate
#: TIFF can declare 30000 x 30000 px, 5.4 GB to decode). Pillow's formats (PNG, JPEG, BMP)
#: stop lower, at Pillow's own 179 MP (twice ``PIL.Image.MAX_IMAGE_PIXELS``).
MAX_FRAME_PIXELS = 250_000_000
_WORK_BYTES_PER_PIXEL = 8  # the float32 grey frame and one float32 temporary
_FLOAT_SLACK = 1e-3  # float frames may overshoot [0, 1] by rounding, not by more
_BLOCK_PIXELS = 1 << 14  # conversion block: ~0.4 MB of RGB and grey, in the core's cache

_LINEAR_RAW = {
    "demosaic_algorithm": rawpy.DemosaicAlgorithm.LINEAR,
    "output_color": rawpy.ColorSpace.raw,
    "output_bps": 16,
    "gamma": (1, 1),
    "no_auto_bright": True,
    "bright": 1.0,
    "adjust_maximum_thr": 0.0,
    "user_wb": [1.0, 1.0, 1.0, 1.0],
    "use_camera_wb": False,
    "use_auto_wb": False,
    "user_flip": 0,
    "highlight_mode": rawpy.HighlightMode.Clip,
    "median_filter_passes": 0,
}


#: Held while fd 2 points at the null device (:func:`libraw_quiet`); take it to write to
#: stderr what must not be lost while a frame decodes in another thread.
STDERR_LOCK = threading.RLock()


@contextlib.contextmanager
def libraw_quiet() -> Iterator[None]:
    """Point file descriptor 2 at the null device for the block, then restore it.

    LibRaw writes its messages to fd 2 with C stdio, below Python's ``sys.stderr``, so only
    swapping the descriptor silences them. Python's own buffered stderr text is flushed
    first so that none of it is lost, and the lock keeps two decoding threads from
    saving each other's redirected descriptor. If fd 2 cannot be duplicated (a process
    without stderr), the block runs unchanged.

    Yields
    ------
    None
        The block runs with fd 2 on the null device.
    """
    with STDERR_LOCK:
        with contextlib.suppress(AttributeError, OSError, ValueError):
            sys.stderr.flush()
        try:
            saved = os.dup(2)
        except OSError:
            yield
            return
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(null, 2)
            finally:
                os.close(null)
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def why_unreadable(exc: BaseException, library: str) -> str:
    while exc.__cause__ is not None:  # imageio wraps Pillow's reason in a generic error
        exc = exc.__cause__
    arg = exc.args[0] if exc.args else ""
    text = arg.decode(errors="replace") if isinstance(arg, bytes) else str(exc)
    return f"{library}: {text or type(exc).__name__}"


def _name(tag: object) -> object:
    return getattr(tag, "name", tag)  # a tifffile enum, or an int it does not know


def _to_grey(arr: np.ndarray, path: Path, bits: int | None = None) -> np.ndarray:
    """(M, N) or (M, N, C) pixels to float32 grey in [0, 1] by a fixed, content-free rule."""
    if arr.ndim not in (2, 3) or arr.size == 0 or (arr.ndim == 3 and arr.shape[2] > 4):
        raise frame_error(path, f"pixels of shape {arr.shape} are not one grey or colour image")
    if arr.dtype.kind == "u":
        scale = 1.0 / (2**bits - 1 if bits else np.iinfo(arr.dtype).max)
    elif arr.dtype.kind in "bf":
        scale, lo, hi = 1.0, float(arr.min()), float(arr.max())
        if not (-_FLOAT_SLACK <= lo and hi <= 1 + _FLOAT_SLACK):  # NaN fails too
            raise frame_error(
                path, f"float pixels span [{lo:.3g}, {hi:.3g}], not [0, 1]; rescale them"
            )
    else:
        raise frame_error(
            path, f"{arr.dtype} pixels are not supported; export 8 or 16-bit unsigned"
        )
    if arr.ndim == 2 or arr.shape[2] < 3:  # grey, or grey + alpha
        grey = (arr if arr.ndim == 2 else arr[..., 0]) * np.float32(scale)
    else:  # drop alpha; float32 accumulation keeps the memory of big RAW frames down
        grey = arr[..., 0] * np.float32(GREY_WEIGHTS[0] * scale)
        grey += arr[..., 1] * np.float32(GREY_WEIGHTS[1] * scale)
        grey += arr[..., 2] * np.float32(GREY_WEIGHTS[2] * scale)
    return np.clip(grey, 0.0, 1.0, out=np.asarray(grey, dtype=np.float32))


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), or None."""
    try:
        with open("/proc/meminfo", "rb") as f:
            for line in f:
                if line.startswith(b"MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_declared_size(path: Path, rows: int, cols: int, bytes_per_pixel: float) -> None:
    """Refuse, before decoding, a frame whose header declares more pixels than a camera
    takes (:data:`MAX_FRAME_PIXELS`) or than the memory available can hold."""
    pixels = int(rows) * int(cols)
    if pixels > MAX_FRAME_PIXELS:
        raise frame_error(
            path,
            f"declares {cols} x {rows} px ({pixels / 1e6:.0f} MP), more than the "
            f"{MAX_FRAME_PIXELS / 1e6:.0f} MP a frame may have; the file is corrupt or not "
            "a camera frame: check or re-export it",
        )
    need, available = pixels * (bytes_per_pixel + _WORK_BYTES_PER_PIXEL), _available_memory()
    if available is not None and need > available:
        raise frame_error(
            path,
            f"{cols} x {rows} px need {need / 1e9:.1f} GB to decode but {available / 1e9:.1f} "
            "GB of memory is free; close other programs, or use smaller frames",
        )


def _check_pillow_size(path: Path) -> None:
    """:func:`check_declared_size` from the header Pillow reads (no pixels decoded)."""
    from PIL import Image  # an imageio dependency

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as img:
                (cols, rows), bands = img.size, len(img.getbands())
    except Image.DecompressionBombError:
        raise frame_error(
            path,
            f"declares more than the {2 * Image.MAX_IMAGE_PIXELS / 1e6:.0f} MP Pillow reads "
            "in a PNG, JPEG or BMP; the file is corrupt or not a camera frame: check it, "
            "or save the frames as TIFF",
        ) from None
    except _DECODE_ERRORS:
        return  # the read itself names what is wrong
    check_declared_size(path, rows, cols, 2 * bands)


def _read_pillow(path: Path, png_bits: int | None = None) -> np.ndarray:
    from PIL import Image

    _check_pillow_size(path)
    try:
        with warnings.catch_warnings(), iio.imopen(path, "r", plugin="pillow") as img:
            # Pillow warns on two lines above 89 MP; the size is checked above.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            mode = str(img.metadata(index=0).get("mode", ""))
            if mode in ("1", "L", "F", "I") or mode.startswith("I;16"):
                arr = img.read(index=0)
            else:  # palette, alpha, CMYK, ...: Pillow converts to grey or RGB
                arr = img.read(index=0, mode="L" if mode in ("LA", "La") else "RGB")
    except _DECODE_ERRORS as exc:
        msg = (
            f"not a readable image ({why_unreadable(exc, 'Pillow')}); check or re-export the file"
        )
        raise frame_error(path, msg) from exc
    if mode == "I":  # 32-bit ints: only old Pillow's reading of a 16-bit grey PNG makes sense
        if png_bits != 16:
            raise frame_error(path, "32-bit integer pixels are not supported; export 8 or 16 bits")
        arr = np.clip(arr, 0, 65535).astype(np.uint16)
    return _to_grey(arr, path)


def _read_tiff(path: Path) -> np.ndarray:
    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages.first
            _check_tiff(path, tif, page)
            stored = page.samplesperpixel * -(-page.bitspersample // 8)
            check_declared_size(path, page.imagelength, page.imagewidth, stored)
            if page.compression not in _TIFF_NATIVE and not HAVE_IMAGECODECS:
                bits, samples = page.bitspersample, page.samplesperpixel
                if bits > 8 and samples > 1:  # Pillow would silently truncate to 8 bits
                    msg = f"{bits}-bit colour {_name(page.compression)} TIFF needs imagecodecs"
                    raise frame_error(path, f"{msg}; pip install imagecodecs or save uncompressed")
                return _read_pillow(path)
            arr, bits = _tiff_pixels(page)
    except FrameError:
        raise
    except _TIFF_ERRORS as exc:
        msg = f"not a readable TIFF ({why_unreadable(exc, 'tifffile')}); check or re-save the file"
        raise frame_error(path, msg) from exc
    return _to_grey(arr, path, bits)


def _check_tiff(path: Path, tif: tifffile.TiffFile, page: tifffile.TiffPage) -> None:
    """Refuse, in one line, a TIFF whose first page is not grey or colour pixels."""
    ph = tifffile.PHOTOMETRIC
    bits, photometric = page.bitspersample, page.photometric
    if tif.is_dng or photometric in (ph.CFA, ph.LINEAR_RAW):  # page 0: a thumbnail
        raise frame_error(path, "holds camera RAW data; give it its RAW extension (.dng, ...)")
    jpeg_ycbcr = photometric == ph.YCBCR and page.compression == 7  # decoded to RGB
    if not isinstance(bits, int) or not (photometric in _TIFF_PHOTOMETRICS or jpeg_ycbcr):
        msg = f"photometric {_name(photometric)}, {bits} bits per sample is not supported"
        raise frame_error(path, f"TIFF {msg}; save the frames as grey or RGB TIFF")
    # A second page of the same size is another frame (a thumbnail is smaller): reading
    # page 0 alone would analyse one frame of the test and say nothing.
    if len(tif.pages) > 1 and tif.pages[1].shape == page.shape:
        raise frame_error(
            path,
            f"holds {len(tif.pages)} images of one size (a stack); save each frame as its "
            "own file (ImageJ: Image > Stacks > Stack to Images)",
        )


def _tiff_pixels(page: tifffile.TiffPage) -> tuple[np.ndarray, int | None]:
    """The page's pixels (M, N) or (M, N, 3), and their significant bits (None: full)."""
    ph = tifffile.PHOTOMETRIC
    bits, photometric = page.bitspersample, page.photometric
    arr = page.asarray()
    if arr.ndim == 3 and page.axes.startswith("S"):  # planar RGB: samples first
        arr = np.moveaxis(arr, 0, -1)
    if photometric == ph.PALETTE:
        rgb = np.take(page.colormap, arr, axis=1, mode="clip")
        return np.moveaxis(rgb, 0, -1), None
    if photometric == ph.MINISWHITE:  # stored 0 is white
        arr = (1.0 if arr.dtype.kind in "bf" else 2**bits - 1) - arr
    return arr, bits if arr.dtype.kind == "u" else None


def read_image(path: Path) -> np.ndarray:
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
    except OSError as exc:
        raise frame_error(
            path, f"cannot be opened ({why_unreadable(exc, 'OS')}); check it"
        ) from exc
    if head[:4] in (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"):  # classic and big TIFF
        return _read_tiff(path)
    png_bits = None
    if head.startswith(b"\x89PNG\r\n\x1a\n") and len(head) == 26:
        png_bits, colour_type = head[24], head[25]
        if png_bits == 16 and colour_type in (2, 4, 6):  # Pillow would keep only 8 bits
            raise frame_error(path, "16-bit colour/alpha PNG is not supported; save 16-bit TIFF")
    return _read_pillow(path, png_bits)


def _rgb16_to_grey(rgb: np.ndarray) -> np.ndarray:
    """(M, N, 3) uint16 linear RGB to float32 grey in [0, 1], block of rows by block.

    The weights and scaling of :func:`_to_grey`, summed by a float32 matrix product over
    the channels of each block (cached, so each pixel is read from memory once); the
    result agrees with :func:`_to_grey` to one float32 rounding (6e-8).
    """
    m, n = rgb.shape[:2]
    scale = 1.0 / 65535  # written as in _to_grey, so the float32 weights are the same
    weights = np.array([np.float32(g * scale) for g in GREY_WEIGHTS], np.float32)
    grey = np.empty((m, n), np.float32)
    rows = max(1, _BLOCK_PIXELS // max(n, 1))
    for r0 in range(0, m, rows):
        out = grey[r0 : r0 + rows]
        np.matmul(rgb[r0 : r0 + rows, :, :3].astype(np.float32), weights, out=out)
        # Every term is >= 0, so only the top needs clipping.
        np.minimum(out, 1.0, out=out)
    return grey


def check_raw_data(raw: rawpy.RawPy, path: Path) -> None:
    """Refuse RAW files whose pixel data are missing: LibRaw may 'decode' them from whatever
    memory it was given (seen: all zeros, stray values, possibly an earlier frame)."""
    size, (rows, cols) = path.stat().st_size, (raw.sizes.raw_height, raw.sizes.raw_width)
    if size < _MIN_RAW_BYTES_PER_PHOTOSITE * rows * cols:
        msg = f"is only {size / 1024:.0f} kB for a {cols} x {rows} sensor: its image data"
        raise frame_error(path, f"{msg} are missing; re-copy the file from the card")
    if raw.raw_type != rawpy.RawType.Flat:
        return
    data = raw.raw_image_visible  # unpacks: only then are the black levels final
    if np.count_nonzero(data) < data.size // 100:
        raise frame_error(path, "over 99 % of its photosites are 0; re-copy it from the card")
    black, white = max(raw.black_level_per_channel), raw.white_level
    if white <= black:
        raise frame_error(path, f"black level {black} >= white level {white}; re-copy the file")


@contextlib.contextmanager
def _open_raw(path: Path) -> Iterator[rawpy.RawPy]:
    """A checked RawPy of ``path``; LibRaw's errors, also those of the caller's decoding
    inside the block, become one-line :class:`FrameError`."""
    try:
        with libraw_quiet(), rawpy.imread(os.fspath(path)) as raw:  # closing frees buffers
            check_raw_data(raw, path)
            yield raw
    except FrameError:
        raise
    except rawpy.LibRawFileUnsupportedError as exc:
        msg = f"not a readable camera RAW file ({why_unreadable(exc, 'LibRaw')})"
        raise frame_error(
            path, f"{msg}; check the file is complete or re-copy it from the card"
        ) from exc
    except (rawpy.LibRawError, *_DECODE_ERRORS) as exc:
        msg = f"its RAW image data cannot be decoded ({why_unreadable(exc, 'LibRaw')})"
        raise frame_error(path, f"{msg}; it may be truncated: re-copy it from the card") from exc


def read_raw(path: Path, raw_route: str) -> np.ndarray:
    with _open_raw(path) as raw:
        if raw_route == "bayer2x2":
            return bin_bayer(raw, path)
        if raw_route == "mosaic":
            return mosaic_grey(raw, path)
        if raw_route == "balanced":
            return balanced_grey(raw, path)
        rgb = raw.postprocess(**_LINEAR_RAW)  # a new array, owned by numpy
    return _rgb16_to_grey(rgb)


def read_raw_both(path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The ``"linear"``, ``"mosaic"`` and ``"balanced"`` frames of one RAW file from one
    unpack; the last two are None when the sensor is not a 2x2 RGB Bayer one."""
    with _open_raw(path) as raw:
        try:
            mosaic = mosaic_grey(raw, path)  # reads the photosites, changes nothing
            balanced = balanced_grey(raw, path)
        except FrameError:
            mosaic = balanced = None
        rgb = raw.postprocess(**_LINEAR_RAW)
    return _rgb16_to_grey(rgb), mosaic, balanced
