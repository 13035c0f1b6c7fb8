"""Frames: image and camera RAW files to float32 grey images (M, N) = (rows, cols) in [0, 1].

Strain comes from differences between frames, so every frame goes through the same fixed
processing: nothing depends on a frame's content (no min/max stretch, auto-brightness, auto
white balance or EXIF rotation). A frame that decodes to a constant image raises FrameError.

Ordinary images (TIFF, PNG, JPEG, BMP)
    Unsigned integers are divided by the largest value of their bit depth (uint8 by 255, uint16
    by 65535, a 12-bit TIFF by 4095); floats must already lie in [0, 1]. Colour goes to grey as
    ``0.2126 R + 0.7152 G + 0.0722 B`` (Rec. 709 weights on the stored values, so an sRGB JPEG
    gives gamma-encoded luma); alpha is dropped and palettes are applied. The file's content,
    not its extension, picks the reader: tifffile for TIFF, Pillow (through imageio) for the
    rest and for the TIFF compressions tifffile decodes only with the optional imagecodecs (LZW,
    JPEG, PackBits). Pillow keeps only 8 bits of 16-bit colour PNG/TIFF, so those raise
    FrameError rather than silently lose precision.

Camera RAW (rawpy / LibRaw)
    Routes ``"linear"``, ``"mosaic"``, ``"balanced"`` and ``"bayer2x2"``: see
    :mod:`._decode`. Sequences default to ``"auto"`` (:func:`sequence_route`): the
    ``"balanced"`` route (no pixel locking on the colour filter's pattern, three times
    faster to read than ``"linear"``) wherever the photosites read alone give the first
    frame as LibRaw does (the ``"mosaic"`` route equals the ``"linear"`` one there);
    ``"linear"`` otherwise, and for single frames.

Sequences
    :class:`FrameSequence` reads lazily and keeps one frame; :func:`prefetch` decodes the
    next frame in a thread while the current one is analysed.
"""

from __future__ import annotations

import collections
import collections.abc
import operator
import os
import re
import warnings
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from decimal import Decimal
from pathlib import Path
from typing import Literal, overload

import numpy as np

from napari_paperstrain.engine._errors import FrameError

# GREY_WEIGHTS and the underscored checks were defined here before the split into
# _decode; callers and tests still import them from frames.
from napari_paperstrain.engine.io._capture_time import capture_time
from napari_paperstrain.engine.io._decode import (
    frame_error,
    read_image,
    read_raw,
    read_raw_both,
    why_unreadable,
)
from napari_paperstrain.engine.io._frame_error import IMAGE_EXTENSIONS, RAW_EXTENSIONS

RawRoute = Literal["auto", "linear", "mosaic", "balanced", "bayer2x2"]
RAW_ROUTES: tuple[str, ...] = ("auto", "linear", "mosaic", "balanced", "bayer2x2")
#: ``"auto"`` trusts the photosites alone (and takes the ``"balanced"`` route) when the
#: ``"mosaic"`` route gives a sequence's first RAW frame to within this of the
#: ``"linear"`` route (LibRaw's 16-bit rounding leaves 2.5e-5).
MOSAIC_TOLERANCE = 1e-4

# ASCII only: Decimal() rejects digits such as '²'. A decimal point between digits is part
# of the number, so t_0.25s sorts before t_0.5s; Decimal, not int(), has no limit on digits.
_NUMBERS = re.compile(r"([0-9]+(?:\.[0-9]+)?)", re.ASCII)


def natural_sort_key(path: str | os.PathLike[str]) -> tuple:
    """Sort key putting IMG_9 before IMG_10 and t_0.25s before t_0.5s, case-insensitively.

    Parameters
    ----------
    path : str or os.PathLike
        A file path; the whole path (folders too) is compared, as POSIX text.

    Returns
    -------
    tuple
        ``(chunks, path)``: the case-folded path split into text and number chunks (digits
        with at most one decimal point between them, compared as numbers), then the path
        itself so that distinct paths never compare equal.
    """
    text = Path(path).as_posix()
    parts = _NUMBERS.split(text.casefold())
    return tuple(Decimal(p) if i % 2 else p for i, p in enumerate(parts)), text


def _names(paths: Sequence[Path], most: int = 6) -> str:
    names = [p.name for p in paths]
    if len(names) > most:
        names = [*names[: most - 2], "...", names[-1]]
    return ", ".join(names)


def _capture_times(paths: Sequence[Path]) -> list[float] | None:
    """Every file's capture time (s), or None when any file carries none."""
    times = []
    with warnings.catch_warnings():  # e.g. Pillow's DecompressionBombWarning: the read says it
        warnings.simplefilter("ignore")
        for path in paths:
            try:
                found = capture_time(path)
            # The order is only advice: a file whose tags cannot be read leaves the names'
            # order, and reading the frame itself reports what is wrong with it.
            except Exception:
                return None
            if found is None:
                return None
            times.append(found.time_s)
    return times


def capture_order(
    paths: Sequence[str | os.PathLike[str]], notes: list[str] | None = None
) -> list[Path]:
    """Files ordered by capture time where every one carries one, else as given.

    A camera's file counter rolls over (``IMG_9999`` then ``IMG_0001``) and names are
    renamed; the capture time (EXIF DateTimeOriginal and SubSecTimeOriginal, or the RAW's
    date: :func:`capture_time`) is when the frame was taken. Equal times keep the given
    order (whole-second times repeat at more than one frame a second).

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        The files in name order.
    notes : list of str, optional
        Where the times and the names disagree, one line naming both orders is appended.

    Returns
    -------
    list of Path
    """
    paths = [Path(p) for p in paths]
    times = _capture_times(paths) if len(paths) > 1 else None
    if times is None:
        return paths
    order = sorted(range(len(paths)), key=times.__getitem__)  # stable: ties keep the names'
    if order == sorted(order):
        return paths
    timed = [paths[i] for i in order]
    if notes is not None:
        notes.append(
            f"the frames' capture times disagree with their names: ordered by capture time "
            f"({_names(timed)}), not by name ({_names(paths)}); to choose the order, list "
            "the files in a text file and give it as --frame-list FILE"
        )
    return timed


def read_frame_list(path: str | os.PathLike[str]) -> list[Path]:
    """The frame files a list file names, in its order: one file a line.

    Parameters
    ----------
    path : str or os.PathLike
        A UTF-8 text file; each line a frame file, relative to the list file's folder
        unless absolute. Blank lines and lines starting with ``#`` are skipped.

    Returns
    -------
    list of Path

    Raises
    ------
    FrameError
        The list cannot be read, names no file, a missing file, or one file twice.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        why = why_unreadable(exc, "OS") if isinstance(exc, OSError) else "not UTF-8 text"
        raise FrameError(f"frame list {path}: cannot be read ({why})", path) from exc
    files, seen = [], {}
    for number, line in enumerate(text.splitlines(), 1):
        name = line.strip()
        if not name or name.startswith("#"):
            continue
        frame = path.parent / name
        if not frame.is_file():
            raise FrameError(
                f"frame list {path.name} line {number}: {name} is not a file in "
                f"{frame.parent}; give one frame file a line, relative to the list's folder",
                path,
            )
        key = os.path.realpath(frame)
        if key in seen:
            raise FrameError(
                f"frame list {path.name} line {number}: {name} is listed twice (line "
                f"{seen[key]}); give each frame once",
                path,
            )
        seen[key] = number
        files.append(frame)
    if not files:
        raise FrameError(f"frame list {path.name} names no frame file; one file a line", path)
    return files


def _kind(path: Path) -> str:
    """'raw' or 'image' for an existing frame file, else FrameError."""
    if path.is_dir():
        raise frame_error(
            path, "is a folder, not an image or RAW file; open it as a sequence instead"
        )
    if not path.is_file():
        raise frame_error(path, f"file not found in {path.parent}; check the path and file name")
    ext = path.suffix.lower()
    if ext in RAW_EXTENSIONS or ext in IMAGE_EXTENSIONS:
        return "raw" if ext in RAW_EXTENSIONS else "image"
    known = " ".join(sorted(IMAGE_EXTENSIONS | RAW_EXTENSIONS))
    raise frame_error(path, f"unknown extension '{path.suffix}'; frames must be one of: {known}")


def read_frame(path: str | os.PathLike[str], raw_route: RawRoute = "linear") -> np.ndarray:
    """Read one image or camera RAW file as a grey frame (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        A file whose extension is in IMAGE_EXTENSIONS or RAW_EXTENSIONS (any case).
    raw_route : {"linear", "mosaic", "balanced", "bayer2x2", "auto"}
        How RAW files are decoded; ignored for ordinary images. ``"auto"``: as
        :func:`sequence_route` decides for this one file (both routes from one unpack).

    Returns
    -------
    ndarray, shape (M, N), float32
        Grey values in [0, 1], indexed (row, col).

    Raises
    ------
    FrameError
        Missing, unreadable, unsupported or blank (constant) file.
    ValueError
        ``raw_route`` not one of :data:`RAW_ROUTES`.
    """
    if raw_route not in RAW_ROUTES:
        raise ValueError(f"raw_route must be one of {RAW_ROUTES}, not {raw_route!r}")
    if raw_route == "auto":
        return sequence_route([path])[1]
    path = Path(path)
    frame = read_raw(path, raw_route) if _kind(path) == "raw" else read_image(path)
    _refuse_constant(frame, path)
    return frame


def _refuse_constant(frame: np.ndarray, path: Path) -> None:
    lo, hi = float(frame.min()), float(frame.max())
    if lo == hi:  # e.g. a blank export, or RAW data LibRaw could not find
        raise frame_error(
            path, f"decodes to a constant image ({lo:.3g}); re-copy it or leave it out"
        )


def sequence_route(paths: Sequence[str | os.PathLike[str]]) -> tuple[RawRoute, np.ndarray]:
    """The RAW route for a sequence, decided on its first frame, and that frame so read.

    The ``"mosaic"`` route applies the ``"linear"`` route's two filters at once to the
    Bayer photosites. Where the first frame, decoded both ways, agrees to
    :data:`MOSAIC_TOLERANCE` inside its border, the photosites read alone are what LibRaw
    reads (a camera whose black levels or geometry LibRaw treats in ways the photosites
    do not show would disagree), and the ``"balanced"`` route is taken: the most
    accurate, and as fast as ``"mosaic"``. Ordinary images, and RAW files from other
    sensors, get ``"linear"`` (for images it means nothing).

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        The sequence's files in order (:func:`list_frames`); only ``paths[0]`` is read,
        so it must not be empty.

    Returns
    -------
    route : {"linear", "balanced"}
        The route for every RAW frame of the sequence.
    frame : ndarray of shape (M, N), float32
        ``paths[0]`` read by that route: grey in [0, 1], indexed (row, col).

    Raises
    ------
    FrameError
        ``paths[0]`` is missing, unreadable, unsupported or decodes to a constant image.
    """
    path = Path(paths[0])
    if _kind(path) != "raw":
        return "linear", read_frame(path)
    linear, mosaic, balanced = read_raw_both(path)
    _refuse_constant(linear, path)
    if mosaic is not None and mosaic.shape == linear.shape and min(linear.shape) > 2:
        if _inner_difference(mosaic, linear) <= MOSAIC_TOLERANCE:
            return "balanced", balanced
    return "linear", linear


def _inner_difference(a: np.ndarray, b: np.ndarray, rows: int = 256) -> float:
    """Largest ``|a - b|`` inside the outermost rows and columns, in cache-sized blocks
    (the whole-frame temporaries of a 26 MP frame took 0.2 s)."""
    worst = 0.0
    for r in range(1, a.shape[0] - 1, rows):
        block = slice(r, min(r + rows, a.shape[0] - 1)), slice(1, -1)
        worst = max(worst, float(np.abs(a[block] - b[block]).max()))
    return worst


def _one_kind(paths: list[Path], where: str) -> list[Path]:
    n_raw = sum(p.suffix.lower() in RAW_EXTENSIONS for p in paths)
    if 0 < n_raw < len(paths):
        raise FrameError(
            f"{where} mixes {n_raw} camera RAW and {len(paths) - n_raw} ordinary "
            "image files (as cameras shooting RAW+JPEG write); move them into "
            "separate folders: every frame of a sequence needs the same "
            "processing",
            paths[0].parent,
        )
    return paths


def _list_folder(folder: Path, notes: list[str] | None) -> list[Path]:
    known = IMAGE_EXTENSIONS | RAW_EXTENSIONS
    try:  # hidden files include macOS '._IMG_0001.CR2' resource forks; sidecars are not frames
        files = [
            p
            for p in folder.iterdir()
            if not p.name.startswith(".") and p.suffix.lower() in known and p.is_file()
        ]
    except OSError as exc:
        raise FrameError(
            f"folder {folder} cannot be listed ({why_unreadable(exc, 'OS')})", folder
        ) from exc
    if not files:
        raise FrameError(
            f"folder {folder} holds no image or RAW files (extensions: "
            f"{' '.join(sorted(known))}); choose the folder of the frames",
            folder,
        )
    files = _one_kind(sorted(files, key=natural_sort_key), f"folder {folder}")
    return capture_order(files, notes)


def list_frames(
    source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    notes: list[str] | None = None,
) -> list[Path]:
    """The frame files of a folder (capture order) or of a list of files (order kept).

    Parameters
    ----------
    source : str, os.PathLike or iterable of them
        A folder, a single file, or files; a list holding one folder counts as that folder.
        Folder listings skip hidden files and other extensions (sidecars: .xmp, .thm, ...).
        A folder's files are in natural order of their names (:func:`natural_sort_key`),
        then by capture time where every file carries one (:func:`capture_order`).
    notes : list of str, optional
        Receives a warning line where a folder's capture times disagree with its names.

    Returns
    -------
    list of Path

    Raises
    ------
    FrameError
        Nothing to read, a missing/unknown file, or camera RAW mixed with ordinary images.
    """
    paths = [Path(source)] if isinstance(source, str | os.PathLike) else [Path(p) for p in source]
    if len(paths) == 1 and paths[0].is_dir():
        return _list_folder(paths[0], notes)
    if not paths:
        raise FrameError("no frame files given; choose a folder or image/RAW files")
    for path in paths:
        _kind(path)
    return _one_kind(paths, "the list of frames")


class FrameSequence(collections.abc.Sequence):
    """Lazy sequence of frames: ``seq[i]`` reads file i; only the last frame read is kept.

    Parameters
    ----------
    paths : iterable of str or os.PathLike
        Frame files, not opened until read (:func:`open_sequence` checks that they exist).
    raw_route : {"auto", "linear", "mosaic", "balanced", "bayer2x2"}
        Passed to :func:`read_frame`; ``"auto"`` is decided when the first frame is read
        (:func:`sequence_route`), and :attr:`raw_route` then says which it took.

    Notes
    -----
    Frames are returned read-only because the returned array is also the cached one: copy it
    before changing it in place. Every frame must have the shape of the first one, else reading
    it raises FrameError; a slice is a new FrameSequence keeping that reference shape.
    """

    def __init__(
        self,
        paths: Iterable[str | os.PathLike[str]],
        raw_route: RawRoute = "auto",
        *,
        _reference: tuple[Path, tuple[int, int]] | None = None,
    ) -> None:
        if raw_route not in RAW_ROUTES:
            raise ValueError(f"raw_route must be one of {RAW_ROUTES}, not {raw_route!r}")
        self._paths = tuple(Path(p) for p in paths)
        self._raw_route: RawRoute = raw_route
        self._reference = _reference  # (first file, its shape) once known
        self._cache: tuple[int, np.ndarray] | None = None

    @property
    def paths(self) -> tuple[Path, ...]:
        """The frame files, in sequence order."""
        return self._paths

    @property
    def raw_route(self) -> RawRoute:
        """How RAW files are decoded (``"auto"`` until the first frame is read)."""
        return self._raw_route

    @property
    def frame_shape(self) -> tuple[int, int]:
        """(M, N) of the first frame, read once if not known yet."""
        if self._reference is None:
            if not self._paths:
                raise FrameError("the frame sequence is empty; choose a folder or files")
            self[0]
        assert self._reference is not None
        return self._reference[1]

    def __len__(self) -> int:
        return len(self._paths)

    @overload
    def __getitem__(self, index: int) -> np.ndarray: ...
    @overload
    def __getitem__(self, index: slice) -> FrameSequence: ...
    def __getitem__(self, index: int | slice) -> np.ndarray | FrameSequence:
        if isinstance(index, slice):
            return FrameSequence(self._paths[index], self._raw_route, _reference=self._reference)
        i = operator.index(index)
        i = i + len(self) if i < 0 else i
        if not 0 <= i < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} frames")
        if self._cache is not None and self._cache[0] == i:
            return self._cache[1]
        if self._reference is None and i != 0:
            self.frame_shape  # noqa: B018 -- the first frame is the reference: read it first
        self._cache = None  # let the previous frame go before the next one is decoded
        if self._raw_route == "auto":  # only ever frame 0: the reference is read first
            self._raw_route, frame = sequence_route(self._paths[i : i + 1])
        else:
            frame = read_frame(self._paths[i], self._raw_route)
        if self._reference is None:
            self._reference = (self._paths[i], frame.shape)
        elif frame.shape != self._reference[1]:
            first, (m, n) = self._reference
            raise frame_error(
                self._paths[i],
                f"frame is {frame.shape[0]} x {frame.shape[1]} px "
                f"(rows x cols) but the first frame {first.name} is {m} x {n} px; all "
                "frames of a sequence must have the same size",
            )
        frame.flags.writeable = False
        self._cache = (i, frame)
        return frame

    def __repr__(self) -> str:
        shape = self._reference[1] if self._reference else "unknown"
        names = f", {self._paths[0].name} .. {self._paths[-1].name}" if self._paths else ""
        return (
            f"FrameSequence({len(self)} frames{names}, frame_shape={shape}, "
            f"raw_route={self._raw_route!r})"
        )


def open_sequence(
    source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    raw_route: RawRoute = "auto",
    *,
    notes: list[str] | None = None,
) -> FrameSequence:
    """A lazy FrameSequence of ``list_frames(source)``; no frame is read yet.

    Parameters
    ----------
    source : str, os.PathLike or iterable of them
        See :func:`list_frames`.
    raw_route : {"auto", "linear", "mosaic", "balanced", "bayer2x2"}
        See :class:`FrameSequence`.
    notes : list of str, optional
        See :func:`list_frames`.

    Returns
    -------
    FrameSequence
        Of the files of ``source`` in :func:`list_frames` order, frame 0 not read yet.

    Raises
    ------
    FrameError
        As :func:`list_frames`: nothing to read, a missing or unknown file, or camera RAW
        mixed with ordinary images.
    ValueError
        ``raw_route`` not one of :data:`RAW_ROUTES`.
    """
    return FrameSequence(list_frames(source, notes=notes), raw_route)


def prefetch(frames: Sequence[np.ndarray], start: int = 0, ahead: int = 1) -> Iterator[np.ndarray]:
    """``frames[start:]`` in order, each next frame decoded in a thread meanwhile.

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        A :class:`FrameSequence` or any sequence of frames.
    start : int
        First index.
    ahead : int
        Frames decoded ahead of the one being used (memory: ``ahead + 2`` frames at most:
        the one in use, the one just returned, and those in flight).

    Yields
    ------
    ndarray of shape (M, N)
        Frame ``start``, then ``start + 1``, ... up to the last, each as
        ``frames[i]`` returns it; nothing when ``start >= len(frames)``.

    Raises
    ------
    FrameError
        Whatever ``frames[i]`` raises (for a :class:`FrameSequence`, a frame that cannot
        be read or has another size than the first) is raised when frame ``i`` is
        reached, not earlier.

    Notes
    -----
    One worker thread, so files are read in order and a :class:`FrameSequence`'s one-frame
    cache is only touched by it. rawpy releases the GIL while LibRaw decodes, so decoding
    overlaps with the analysis of the previous frame. Threads, not processes: a forked
    child deadlocks in LibRaw's OpenMP.
    """
    n = len(frames)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="paperstrain-decode")
    try:
        pending = collections.deque()
        following = start
        while following < min(start + ahead, n):
            pending.append(pool.submit(frames.__getitem__, following))
            following += 1
        while pending:
            future = pending.popleft()
            if following < n:
                pending.append(pool.submit(frames.__getitem__, following))
                following += 1
            frame = future.result()
            del future  # the future must not keep the frame alive once it is used
            yield frame
            del frame
    finally:
        # Stopped early (an error, or the consumer let go): drop what was not started.
        pool.shutdown(wait=True, cancel_futures=True)
