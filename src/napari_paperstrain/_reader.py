"""napari reader: a folder or list of frame files as ONE lazy (F, M, N) image stack.

A tensile test is hundreds of 20-megapixel RAW files; decoding them all before showing
the first would take minutes and gigabytes. The stack is therefore a dask array of
delayed reads: napari decodes a frame only when the slider shows it. Only the first
frame is read up front, for the frame shape and the contrast limits.

The layer is opened with napari's dask cache off (``cache=False``): by default napari
keeps every frame it has shown, up to a quarter of the machine's memory, so scrolling
through a sequence of 26-megapixel frames (100 MB each as float32) would grow the
process by gigabytes. Without it the memory stays at about two frames whatever the
scrolling, and showing a frame again costs one decode (``benchmarks/bench_reader.py``).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import dask.array as da
import numpy as np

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


class _FrameBlocks:
    """The block function of the stack: block (i, 0, 0) is frame i as a (1, M, N) array.

    Frame 0 is decoded once, up front, and kept (it gives the shape and the contrast
    limits, and the ROI is picked on it); the others are decoded each time they are
    asked for.
    """

    def __init__(self, paths: Sequence[Path]) -> None:
        self.paths = list(paths)
        self.frame0 = read_frame(self.paths[0])

    def __call__(self, block_id: tuple[int, int, int]) -> np.ndarray:
        i = block_id[0]
        if i == 0:
            return self.frame0[np.newaxis]
        path = self.paths[i]
        frame = read_frame(path)
        if frame.shape != self.frame0.shape:
            (m, n), (m0, n0) = frame.shape, self.frame0.shape
            raise FrameError(
                f"{path.name}: frame is {m} x {n} px but the first frame "
                f"{self.paths[0].name} is {m0} x {n0} px; all frames of a sequence "
                "must have the same size",
                path,
            )
        return frame[np.newaxis]


def lazy_stack(paths: Sequence[Path]) -> tuple[da.Array, np.ndarray]:
    """A dask (F, M, N) float32 stack decoding one file per frame, on demand.

    Parameters
    ----------
    paths : sequence of Path
        Frame files in sequence order.

    Returns
    -------
    stack : dask.array.Array
        One chunk per frame; frame 0 is the already-read array, the others are read
        when computed.
    frame0 : ndarray (M, N)
        The first frame (read to learn the shape).
    """
    blocks = _FrameBlocks(paths)
    m, n = blocks.frame0.shape
    stack = da.map_blocks(
        blocks,
        chunks=((1,) * len(blocks.paths), (m,), (n,)),
        dtype=np.float32,
        meta=np.empty((0, 0, 0), np.float32),
        # Named, not tokenized: dask would hash the whole of frame 0 to name the stack.
        name=f"paperstrain-frames-{uuid.uuid4().hex}",
    )
    return stack, blocks.frame0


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
        # One decode per frame shown beats holding every frame shown (module docstring).
        "cache": False,
    }
    return [(stack, kwargs, "image")]
