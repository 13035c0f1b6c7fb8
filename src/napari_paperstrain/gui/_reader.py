"""napari reader: a folder or list of frame files as ONE lazy (F, M, N) image stack.

A tensile test is hundreds of 20-megapixel RAW files; decoding them all before showing
the first would take minutes and gigabytes. The stack is therefore a dask array of
delayed reads: napari decodes a frame only when the slider shows it. Only the first
frame is read up front, for the frame shape and the contrast limits.

The layer is opened with napari's dask cache off (``cache=False``): by default napari
keeps every frame it has shown, up to a quarter of the machine's memory, so scrolling
through a sequence of 26-megapixel frames (100 MB each as float32) would grow the
process by gigabytes. Without it the memory stays at a few frames whatever the
scrolling, and showing a frame again costs one decode (``benchmarks/bench_reader.py``).

Once a frame has been asked for, the next one is decoded in a background thread
(:mod:`._frame_cache`: at most two frames held besides frame 0), so stepping forward
through the sequence finds the frame ready instead of freezing the window for a decode.

A frame that cannot be read (a damaged file among good ones) is shown blank, with one
warning naming the file (:class:`ShownStack`); tracking and the preview still stop at it
with its error, as ``paperstrain analyze`` does. A first frame that cannot be read opens
nothing, with one error line naming the file.

napari asks which reader to use when several accept a file (its own image reader takes
TIFF and PNG too): choose "Paper strain" and tick "Remember this choice" once, or set it
under File > Preferences > Plugins > File extension readers; the analysis widget's
"Open frames" opens a folder with this reader directly.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import dask.array as da
import numpy as np
from napari.utils.notifications import show_error, show_warning

from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import IMAGE_EXTENSIONS, RAW_EXTENSIONS, list_frames
from napari_paperstrain.gui._frame_cache import PrefetchCache, showing_blank
from napari_paperstrain.gui._state import axis_labels

__all__ = ["FRAME_PATHS_KEY", "ShownStack", "lazy_stack", "napari_get_reader", "read_sequence"]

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
    return _read_for_napari


#: napari's "read but nothing to add" answer: the reader said why itself.
_NOTHING_READ = [(None,)]


def _read_for_napari(path: PathOrPaths) -> list:
    """:func:`read_sequence` for napari: a file that cannot be read is one error line.

    A frame sequence whose first file is damaged or not an image is the user's input,
    not a bug: raised, napari would show a toast with "View Traceback" and print the
    whole traceback. Any other exception is a bug and still reaches napari as one.
    """
    try:
        return read_sequence(path)
    except FrameError as exc:
        show_error(f"paperstrain: cannot open the frames: {' '.join(str(exc).split())}")
        return _NOTHING_READ


class ShownStack(da.Array):
    """The reader's dask stack: napari shows a frame that cannot be read as a blank.

    napari materialises what it shows with ``np.asarray(data[index])``, on the layer's
    insertion too: a frame that raises there leaves a layer with nothing behind it (a
    blank canvas on every frame, and removing it fails). Here ``__array__`` gives zeros
    of the frame's shape and dtype for such a frame and warns once naming the file.
    ``compute()``, which the engine's frames (``LayerFrames``) call, still raises the
    :class:`~.engine.FrameError`: tracking and the preview never analyse a blank.
    Slicing keeps the class, so ``data[index]`` behaves the same way. The blank relies on
    dask running the blocks with the caller's context (:func:`._frame_cache.showing_blank`);
    without it the frame raises, as before, and is never blank for anyone.
    """

    def __getitem__(self, index: Any) -> ShownStack:
        part = super().__getitem__(index)
        return part if isinstance(part, ShownStack) else _shown(part)

    def __array__(self, dtype: Any = None, copy: bool | None = None, **kwargs: Any) -> np.ndarray:
        with showing_blank() as blanked:
            array = super().__array__(dtype, copy=copy, **kwargs)
        for index, exc in blanked:
            message = " ".join(str(exc).split())
            # The frame as the slider numbers it (from 0).
            show_warning(f"{message} (frame {index} is shown blank; tracking stops at it)")
        return array

    # A copy (napari duplicating the layer: deepcopy) or a pickle shows it blank too.
    def copy(self) -> ShownStack:
        return _shown(super().copy())

    def __reduce__(self) -> tuple:
        _, args = super().__reduce__()
        return ShownStack, args


def _shown(array: da.Array) -> ShownStack:
    return ShownStack(array.dask, array.name, array.chunks, meta=array)


def lazy_stack(paths: Sequence[Path], prefetch: bool = True) -> tuple[ShownStack, np.ndarray]:
    """A dask (F, M, N) float32 stack decoding one file per frame, on demand.

    Parameters
    ----------
    paths : sequence of Path
        Frame files in sequence order.
    prefetch : bool
        Decode frame i + 1 in a background thread once frame i is asked for, so that
        stepping forward does not wait a whole decode (:mod:`._frame_cache`; False only
        to measure what it saves).

    Returns
    -------
    stack : ShownStack
        A dask array of one chunk per frame; frame 0 is the already-read array, the
        others are read when computed (:func:`._frame_cache.cache_of` gives the cache
        behind it); napari shows one that cannot be read as a blank.
    frame0 : ndarray (M, N)
        The first frame (read to learn the shape).
    """
    cache = PrefetchCache(paths, prefetch=prefetch)
    m, n = cache.frame0.shape
    # Named, not tokenized: dask would hash the whole of frame 0 to name the stack.
    name = f"paperstrain-frames-{uuid.uuid4().hex}"
    stack = da.map_blocks(
        cache.block,
        chunks=((1,) * len(cache), (m,), (n,)),
        dtype=np.float32,
        meta=np.empty((0, 0, 0), np.float32),
        name=name,
    )
    cache.register(name)
    return _shown(stack), cache.frame0


def read_sequence(path: PathOrPaths, prefetch: bool = True) -> list[LayerData]:
    """Read a folder or list of frames as one lazy image layer.

    Parameters
    ----------
    path : str, os.PathLike or sequence of them
    prefetch : bool
        As in :func:`lazy_stack` (napari calls this with the path only: prefetch on).

    Returns
    -------
    list of (data, kwargs, "image")
    """
    paths = list_frames(path)
    stack, frame0 = lazy_stack(paths, prefetch=prefetch)
    source = Path(paths[0]).parent if len(paths) > 1 else Path(paths[0])
    kwargs = {
        "name": source.name or str(source),
        # Frames are in [0, 1] by construction; frame 0 gives a tighter, still fixed, range
        # so that the slider never triggers a read of every frame to compute limits.
        "contrast_limits": [float(frame0.min()), float(frame0.max())],
        "axis_labels": axis_labels(stack.ndim),
        "metadata": {FRAME_PATHS_KEY: [str(p) for p in paths]},
        # One decode per frame shown beats holding every frame shown (module docstring).
        "cache": False,
    }
    return [(stack, kwargs, "image")]
