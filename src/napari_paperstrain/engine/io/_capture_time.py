"""Capture times of image and camera RAW files, from their tags (no pixel data read).

EXIF DateTimeOriginal + SubSecTimeOriginal (+ OffsetTimeOriginal), else the Digitized tags;
never IFD0 DateTime, which editors rewrite (the gfrp_canon_dslr JPEGs carry one ten days
after the test). Pillow reads JPEG and other images; tifffile's tag reader TIFF and
TIFF-based RAW (CR2, NEF, DNG, ARW, ...). Other RAW (CRW, CR3, RAF...) and TIFF RAW without
those tags (KDC) fall back on rawpy's ``raw.other.timestamp``: whole seconds, from whichever
date tag LibRaw found. Used to order a folder's frames (:func:`list_frames`) and to
synchronise them with the testing machine (``engine.rig``).
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import rawpy
import tifffile

from napari_paperstrain.engine.io._frame_error import RAW_EXTENSIONS

__all__ = ["READ_ERRORS", "ImageTime", "capture_time"]

# (DateTime, SubSecTime, OffsetTime) x (Original, Digitized); 34665 is the EXIF IFD.
_TAGS, _EXIF_IFD = ((36867, 37521, 36881), (36868, 37522, 36882)), 34665
_STAMP = re.compile(r"\s*(\d{4})[:-](\d\d)[:-](\d\d)[ T](\d\d):(\d\d):(\d\d)", re.ASCII)
_OFFSET = re.compile(r"\s*([+-])(\d\d):?(\d\d)", re.ASCII)
_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"IIRO", b"IIRS", b"IIU\x00")  # + ORF and RW2 variants
#: What Pillow, tifffile and LibRaw raise on damaged files (Pillow: SyntaxError and
#: EOFError too): what reading a file's capture time can raise, for callers to catch.
READ_ERRORS = (OSError, ValueError, EOFError, SyntaxError, IndexError, KeyError, TypeError,
                NotImplementedError, struct.error, zlib.error, rawpy.LibRawError)  # fmt: skip


@dataclass(frozen=True)
class ImageTime:
    """When one image was taken.

    Attributes
    ----------
    path : Path
    time_s : float
        The camera's wall-clock time as seconds since 1970 (read as if it were UTC).
    resolution_s : float
        0.01 for two sub-second digits, 1.0 without sub-seconds.
    utc_offset_s : float or None
        The EXIF OffsetTime, when the camera wrote one (UTC = time_s - utc_offset_s).
    source : str
        ``'exif'`` (Pillow), ``'tiff'`` (tifffile) or ``'libraw'`` (rawpy).
    """

    path: Path
    time_s: float
    resolution_s: float
    utc_offset_s: float | None
    source: str


def _text(value: object) -> str:
    text = value.decode("latin-1") if isinstance(value, bytes) else str(value or "")
    return text.strip("\x00 ")


def _from_tags(tags: dict[int, object]) -> tuple[float, float, float | None] | None:
    """(time_s, resolution_s, utc_offset_s) from an EXIF tag dictionary, or None."""
    for stamp_tag, sub_tag, offset_tag in _TAGS:
        m = _STAMP.match(_text(tags.get(stamp_tag)))
        if m is None:
            continue
        try:
            wall = _dt.datetime(*map(int, m.groups()), tzinfo=_dt.UTC)
        except ValueError:  # 0000:00:00 00:00:00 written by cameras whose clock was not set
            continue
        sub = re.match(r"\d+", _text(tags.get(sub_tag)), re.ASCII)
        digits = sub.group()[:9] if sub else ""
        time_s = wall.timestamp() + (int(digits) / 10 ** len(digits) if digits else 0.0)
        off = _OFFSET.match(_text(tags.get(offset_tag)))
        sign = off and (1 if off.group(1) == "+" else -1)
        offset = sign * (int(off.group(2)) * 3600 + int(off.group(3)) * 60) if off else None
        return time_s, 10.0 ** -len(digits) if digits else 1.0, offset
    return None


def _tiff_tags(path: Path) -> dict[int, object]:
    with tifffile.TiffFile(path) as tif:
        tags = {t.code: t.value for t in tif.pages.first.tags}  # TIFF/EP: EXIF tags in IFD0
    codes = {name: code for code, name in tifffile.TIFF.TAGS.items()}  # tifffile names them
    exif = tags.get(_EXIF_IFD) if isinstance(tags.get(_EXIF_IFD), dict) else {}
    return {**tags, **{codes[k]: v for k, v in exif.items() if k in codes}}


def _pillow_tags(path: Path) -> dict[int, object]:
    from PIL import Image  # an imageio dependency; imported here as only JPEGs need it

    with Image.open(path) as img:
        exif = img.getexif()
        return {**dict(exif), **dict(exif.get_ifd(_EXIF_IFD))}


def _libraw_time(path: Path) -> tuple[float, float, float | None] | None:
    with rawpy.imread(str(path)) as raw:
        stamp = raw.other.timestamp
    # LibRaw parses the local wall-clock time with mktime() and rawpy converts it back with
    # fromtimestamp(), so the naive datetime is the camera's wall clock again.
    if stamp is None or stamp.year <= 1970:  # time_t 0: LibRaw found no date
        return None
    return stamp.replace(tzinfo=_dt.UTC).timestamp(), 1.0, None


def capture_time(path: str | os.PathLike[str]) -> ImageTime | None:
    """The capture time of one image or RAW file, or None when it carries none.

    Parameters
    ----------
    path : str or os.PathLike
        An image or camera RAW file (which tags are read: the module docstring).

    Returns
    -------
    ImageTime or None

    Raises
    ------
    OSError, ValueError, ...
        One of :data:`READ_ERRORS` when the file or its tags cannot be read.
    """
    path = Path(path)
    with open(path, "rb") as f:
        magic = f.read(4)
    found, source = None, "exif"
    raw = path.suffix.lower() in RAW_EXTENSIONS
    if magic in _TIFF_MAGIC:
        found, source = _from_tags(_tiff_tags(path)), "tiff"
    elif not raw:
        found = _from_tags(_pillow_tags(path))
    if found is None and raw:
        found, source = _libraw_time(path), "libraw"
    return None if found is None else ImageTime(path, found[0], found[1], found[2], source)
