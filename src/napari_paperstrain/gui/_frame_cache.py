"""The frames behind the reader's lazy stack: decoded on demand, the next one ahead.

napari decodes the frame it is asked to show on its GUI thread, so stepping to the next
frame of a RAW sequence freezes the window for a whole decode (about a second for a
20-megapixel file). Users mostly step forward, so once frame i has been asked for,
frame i + 1 is decoded in a background thread while the user looks at frame i; the next
step then finds it ready (or waits only for the rest of its decode).

Memory is bounded: besides frame 0 (kept for good: the ROI is picked and the grid
assigned on it), at most :data:`EXTRA_FRAMES` frames are held, counting the one being
decoded ahead. One of them is the frame napari shows, which napari holds anyway.

Threads, never processes: LibRaw's OpenMP deadlocks in a forked child, and rawpy releases
the GIL while it decodes, so the GUI thread keeps running meanwhile.

A frame that cannot be read raises its :class:`~.engine.FrameError`, except within
:func:`showing_blank` (napari's display, :class:`.._reader.ShownStack`): there it is a
blank placeholder, as napari cannot show a frame that raises (its layer breaks when it
is the first frame shown). The engine's reads are never within it, so tracking and the
preview stop at such a frame with its error instead of analysing a blank.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import CancelledError, Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import read_frame, sequence_route

__all__ = ["EXTRA_FRAMES", "CacheStats", "PrefetchCache", "cache_of", "showing_blank"]

#: Frames held besides frame 0: the last one asked for and the one decoded ahead.
EXTRA_FRAMES = 2

# Stack name -> its cache, so that a layer's data leads back to its cache (tests and
# benchmarks read the counts). Weak: the cache lives exactly as long as the dask graph.
_CACHES: weakref.WeakValueDictionary[str, PrefetchCache] = weakref.WeakValueDictionary()

# Set (to a list collecting what was blanked) only while napari's display materialises a
# slice. A context variable, not a flag: dask runs the blocks in its pool threads with the
# caller's context, so a worker tracking at the same time still gets its errors.
_BLANKED: contextvars.ContextVar[list[tuple[int, FrameError]] | None] = contextvars.ContextVar(
    "paperstrain_blanked", default=None
)


@contextlib.contextmanager
def showing_blank() -> Iterator[list[tuple[int, FrameError]]]:
    """Within: a frame that cannot be read is blank (zeros) instead of raising.

    Only for display. Yields a list that receives ``(index, error)`` for each frame
    blanked for the first time (one warning per file, however often it is shown).
    """
    blanked: list[tuple[int, FrameError]] = []
    token = _BLANKED.set(blanked)
    try:
        yield blanked
    finally:
        _BLANKED.reset(token)


@dataclass(frozen=True)
class CacheStats:
    """How the frames asked for were obtained (frame 0, read at open, is not counted).

    Attributes
    ----------
    on_demand : int
        Frames decoded by the thread that asked for them (the caller waited a whole decode).
    ahead : int
        Frames decoded in the background thread.
    served_ahead : int
        Requests answered by a frame decoded ahead (ready, or still being decoded).
    served_kept : int
        Requests answered by a frame kept from an earlier request.
    """

    on_demand: int = 0
    ahead: int = 0
    served_ahead: int = 0
    served_kept: int = 0


class PrefetchCache:
    """Frames of a sequence of files, each decoded when asked for, the next one ahead.

    Parameters
    ----------
    paths : sequence of Path
        Frame files in sequence order; frame 0 is read at once (shape, contrast limits).
    prefetch : bool
        Decode frame i + 1 in a background thread after frame i is asked for (False: each
        frame is decoded by the thread that asks for it, as a plain lazy stack would).
    read : callable, optional
        ``read(path) -> ndarray (M, N)``; default :func:`~.engine.io.read_frame` by
        the RAW route :func:`~.engine.io.sequence_route` picks on frame 0, as
        ``paperstrain analyze`` and ``run`` read the same files.

    Notes
    -----
    :meth:`get` may be called from any thread (napari's GUI thread, the preview and
    tracking workers) at the same time; one lock guards the held frames and the decode
    in flight, never held during a decode.
    """

    def __init__(
        self,
        paths: Sequence[Path],
        prefetch: bool = True,
        read: Callable[[Path], np.ndarray] | None = None,
    ) -> None:
        self.paths = [Path(p) for p in paths]
        self.prefetch = prefetch
        if read is None:
            route, self.frame0 = sequence_route(self.paths)
            self._read = functools.partial(read_frame, raw_route=route)
        else:
            self._read = read
            self.frame0 = read(self.paths[0])
        self._init_state()

    def _init_state(self) -> None:
        self._lock = threading.Lock()
        self._kept: OrderedDict[int, np.ndarray] = OrderedDict()  # oldest first
        self._ahead: dict[int, Future] = {}  # frames being decoded in the background
        self._pool: ThreadPoolExecutor | None = None
        self._counts = dict.fromkeys(("on_demand", "ahead", "served_ahead", "served_kept"), 0)
        self._blanked: set[int] = set()  # frames shown blank already (warned once)

    # A dask graph may be pickled or deep-copied (napari duplicating a layer): the frames
    # and the files travel, the lock, the thread and the held frames are made afresh.
    def __getstate__(self) -> dict:
        keep = ("paths", "prefetch", "_read", "frame0")
        return {k: self.__dict__[k] for k in keep}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._init_state()

    def __len__(self) -> int:
        return len(self.paths)

    def register(self, name: str) -> None:
        """Make :func:`cache_of` find this cache from the dask array named ``name``."""
        _CACHES[name] = self

    @property
    def stats(self) -> CacheStats:
        """The counts so far (a snapshot)."""
        with self._lock:
            return CacheStats(**self._counts)

    def held(self) -> list[int]:
        """Indices of the frames held or being decoded ahead, besides frame 0 (sorted)."""
        with self._lock:
            return sorted({*self._kept, *self._ahead})

    def is_held(self, index: int) -> bool:
        """Whether frame ``index`` is ready without a decode (frame 0 always is).

        Parameters
        ----------
        index : int
        """
        with self._lock:
            return index == 0 or index in self._kept

    def get(self, index: int) -> np.ndarray:
        """Frame ``index``; then frame ``index + 1`` starts decoding in the background.

        Parameters
        ----------
        index : int
            0 <= index < len(self).

        Returns
        -------
        ndarray of shape (M, N), float32
            Shared with the cache: do not write into it.

        Raises
        ------
        FrameError
            The file cannot be read or its size differs from frame 0's (also when the
            failure happened while it was decoded ahead).
        """
        if index == 0:
            self._start_ahead(1)
            return self.frame0
        with self._lock:
            frame = self._kept.get(index)
            future = self._ahead.get(index) if frame is None else None
            if frame is not None:
                self._kept.move_to_end(index)  # the newest: evicted last
                self._counts["served_kept"] += 1
        if future is not None:
            try:
                frame = future.result()  # the rest of a decode already under way
            except CancelledError:
                pass  # still queued when another thread's step dropped it as stale
            else:
                with self._lock:
                    self._counts["served_ahead"] += 1
        if frame is None:
            frame = self._decode(index)
            with self._lock:
                self._counts["on_demand"] += 1
                self._hold(index, frame)
        self._start_ahead(index + 1)
        return frame

    def _decode(self, index: int) -> np.ndarray:
        path = self.paths[index]
        frame = self._read(path)
        if frame.shape != self.frame0.shape:
            (m, n), (m0, n0) = frame.shape, self.frame0.shape
            raise FrameError(
                f"{path.name}: frame is {m} x {n} px but the first frame "
                f"{self.paths[0].name} is {m0} x {n0} px; all frames of a sequence "
                "must have the same size",
                path,
            )
        return frame

    def _hold(self, index: int, frame: np.ndarray) -> None:
        # Under the lock. The frames being decoded count against the bound too: they will
        # be held once done.
        self._kept[index] = frame
        self._kept.move_to_end(index)
        while self._kept and len(self._kept) + len(self._ahead) > EXTRA_FRAMES:
            oldest = next(iter(self._kept))
            if oldest == index and len(self._kept) == 1:
                break  # the frame just asked for stays, whatever is in flight
            del self._kept[oldest]

    def _start_ahead(self, index: int) -> None:
        if not self.prefetch or index >= len(self.paths):
            return
        with self._lock:
            if index in self._kept or index in self._ahead:
                return
            # A decode queued for a frame the user has already stepped past is useless:
            # drop it (one that has started runs to its end: LibRaw cannot be stopped).
            for k, stale in list(self._ahead.items()):
                if stale.cancel():
                    del self._ahead[k]
            if self._pool is None:
                self._pool = ThreadPoolExecutor(1, thread_name_prefix="paperstrain-ahead")
            self._ahead[index] = self._pool.submit(self._decode_ahead, index)
            # Make room now: the frame in flight is counted from the start.
            while len(self._kept) > max(EXTRA_FRAMES - len(self._ahead), 1):
                del self._kept[next(iter(self._kept))]

    def _decode_ahead(self, index: int) -> np.ndarray:
        try:
            frame = self._decode(index)
        except BaseException:
            with self._lock:
                self._ahead.pop(index, None)
            raise  # kept by the future: raised when (and only if) the frame is asked for
        with self._lock:
            self._ahead.pop(index, None)
            self._counts["ahead"] += 1
            self._hold(index, frame)
        return frame

    def wait_ahead(self, timeout: float | None = None) -> None:
        """Block until the decodes running ahead are done (errors are not raised here).

        Parameters
        ----------
        timeout : float, optional
            Seconds to wait for each decode (None: as long as it takes).
        """
        with self._lock:
            futures = list(self._ahead.values())
        for future in futures:
            with contextlib.suppress(CancelledError, TimeoutError):
                future.exception(timeout)  # the error stays in the future for get()

    def block(self, block_id: tuple[int, int, int]) -> np.ndarray:
        """The dask block function: block (i, 0, 0) is frame i as a (1, M, N) array.

        Raises
        ------
        FrameError
            Frame i cannot be read, unless within :func:`showing_blank` (zeros then).
        """
        index = block_id[0]
        try:
            frame = self.get(index)
        except FrameError as exc:
            blanked = _BLANKED.get()
            if blanked is None:
                raise  # an engine read: it must stop here, never analyse a blank
            with self._lock:
                first_time = index not in self._blanked
                self._blanked.add(index)
            if first_time:
                blanked.append((index, exc))
            frame = np.zeros_like(self.frame0)
        return frame[np.newaxis]


def cache_of(stack: object) -> PrefetchCache | None:
    """The :class:`PrefetchCache` behind a stack made by the reader (None for other data).

    Parameters
    ----------
    stack : dask.array.Array or any array
        E.g. an image layer's ``data``.
    """
    name = getattr(stack, "name", None)
    return _CACHES.get(name) if isinstance(name, str) else None
