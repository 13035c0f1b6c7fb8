"""napari reader: a folder or list of frame files as ONE lazy (F, M, N) image stack.

A tensile test is hundreds of 20-megapixel RAW files; decoding them all before showing
the first would take minutes and gigabytes. The stack is therefore a dask array of
delayed reads: napari decodes a frame only when the slider shows it. Only the first
frame is read up front, for the frame shape and the contrast limits.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import dask.array as da
import numpy as np
from dask import delayed

from .engine.frames import IMAGE_EXTENSIONS, RAW_EXTENSIONS, FrameError, list_frames, read_frame

__all__ = ["FRAME_PATHS_KEY", "lazy_stack", "napari_get_reader", "read_sequence"]

PathOrPaths = str | os.PathLike | Sequence[str | os.PathLike]
LayerData = tuple[Any, dict, str]

#: Layer metadata key holding the frame files (the results export names rows after them).
FRAME_PATHS_KEY = "paperstrain_frame_paths"


def _supported(path: Path) -> bool:
    return path.is_dir() or path.suffix.lower() in IMAGE_EXTENSIONS | RAW_EXTENSIONS


def napari_get_reader(path: PathOrPaths) -> Callable[[PathOrPaths], list[LayerData]] | None:
    """Return :func:`read_sequence` if ``path`` is a folder or frame file(s), else None.

    Parameters
    ----------
    path : str, os.PathLike or sequence of them
        What the user dropped or opened.

    Returns
    -------
    callable or None
        None lets napari try other readers (unknown extension, folder without frames).
    """
    paths = [path] if isinstance(path, str | os.PathLike) else list(path)
    if not paths or not all(_supported(Path(p)) for p in paths):
        return None
    try:
        list_frames(paths)
    except FrameError:
        # A folder holding no frames is not ours to open; napari reports "no reader".
        return None
    return read_sequence


def _read_checked(path: Path, shape: tuple[int, int], first: Path) -> np.ndarray:
    frame = read_frame(path)
    if frame.shape != shape:
        raise FrameError(
            f"{path.name}: frame is {frame.shape[0]} x {frame.shape[1]} px but the first "
            f"frame {first.name} is {shape[0]} x {shape[1]} px; all frames of a sequence "
            "must have the same size",
            path,
        )
    return frame


def lazy_stack(paths: Sequence[Path]) -> tuple[da.Array, np.ndarray]:
    """A dask (F, M, N) float32 stack decoding one file per frame, on demand.

    Parameters
    ----------
    paths : sequence of Path
        Frame files in sequence order.

    Returns
    -------
    stack : dask.array.Array
        One chunk per frame; frame 0 is the already-read array, the others are delayed.
    frame0 : ndarray (M, N)
        The first frame (read to learn the shape).
    """
    frame0 = read_frame(paths[0])
    shape = frame0.shape
    chunks = [da.from_array(frame0, chunks=shape)]
    for p in paths[1:]:
        lazy = delayed(_read_checked, pure=True)(p, shape, paths[0])
        chunks.append(da.from_delayed(lazy, shape=shape, dtype=np.float32))
    return da.stack(chunks), frame0


def read_sequence(path: PathOrPaths) -> list[LayerData]:
    """Read a folder or list of frames as one lazy image layer.

    Parameters
    ----------
    path : str, os.PathLike or sequence of them

    Returns
    -------
    list of (data, kwargs, "image")
    """
    paths = list_frames(path)
    stack, frame0 = lazy_stack(paths)
    source = Path(paths[0]).parent if len(paths) > 1 else Path(paths[0])
    kwargs = {
        "name": source.name or str(source),
        # Frames are in [0, 1] by construction; frame 0 gives a tighter, still fixed, range
        # so that the slider never triggers a read of every frame to compute limits.
        "contrast_limits": [float(frame0.min()), float(frame0.max())],
        "metadata": {FRAME_PATHS_KEY: [str(p) for p in paths]},
    }
    return [(stack, kwargs, "image")]
