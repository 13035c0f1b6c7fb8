"""A folder the camera is still writing into, as a growing sequence of frames.

With tethered shooting the camera (or a copy) writes each frame into a folder as it is
taken. :class:`LiveFrames` follows the folder in a thread and hands out each frame once its
file is complete, so that :func:`~napari_paperstrain.workflow.iter_run` tracks the frames
as they come: the one run sequence, whose results are then those of ``analyze`` on the
folder afterwards.

A file is taken only when complete:

* its name is a frame's (the extensions ``analyze`` reads, not hidden): a temporary name
  renamed at the end (``IMG_0001.CR2.part`` to ``IMG_0001.CR2``) is taken after the rename;
* its size and modification time have not changed for ``settle_s`` by this process's
  clock (file times may be seconds coarse on a memory card or a share);
* it is not locked (an ``flock`` held by the writer), and it opens;
* it decodes: the decode that checks it is the frame tracked (one decode per frame).

A file that stays unreadable for ``unreadable_s`` gets one warning and is left out (taken
again if it changes later). Files complete at the same time are taken in capture-time
order (:func:`~napari_paperstrain.engine.rig.read_image_time`, by name without one). A
file that completes after a later one (by capture time, else by name) has been tracked is
*late*: the live pass cannot go back for it, so it is left out of the live view. The
final results are of :attr:`LiveFrames.final_paths`, every complete frame in ``analyze``'s
order (by name); when the frames were taken in another order, the caller runs the
sequence again in that order.

The frames are decoded at most ``ahead`` files ahead of the tracking (memory: that many
frames); when they complete faster than they are tracked, :meth:`LiveFrames.lag` says by
how many frames and seconds the tracking is behind: every frame is still tracked.
"""

from __future__ import annotations

import collections
import collections.abc
import contextlib
import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import FrameError, MachineError
from napari_paperstrain.engine.io import (
    IMAGE_EXTENSIONS,
    RAW_EXTENSIONS,
    MachineLog,
    natural_sort_key,
    read_frame,
    read_machine_log,
    sequence_route,
)
from napari_paperstrain.engine.rig import force_at, read_image_time

try:  # POSIX: a writer's advisory lock says the file is not finished
    import fcntl
except ImportError:  # pragma: no cover - Windows: a file being written does not open
    fcntl = None

__all__ = ["LiveFrames", "LiveLog"]

_KNOWN = IMAGE_EXTENSIONS | RAW_EXTENSIONS
_THREAD = "paperstrain-live"


class _FollowerQuiet(logging.Filter):
    """Drops the readers' log records from the follower thread: a file it retries while
    it is written, or leaves out, is reported once by the follower itself."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.threadName != _THREAD


_QUIET = _FollowerQuiet()


@dataclass
class _Seen:
    """What the follower knows about one file of the folder."""

    stat: tuple[int, int]  # size, mtime_ns
    since: float  # monotonic time this stat was first seen
    failed_at: float | None = None  # first failed decode of this stat
    why: str = ""
    state: str = "new"  # new, ready, queued, taken, late, skipped
    completed_at: float = 0.0
    capture_s: float | None = field(default=None)
    timed: bool = False  # capture time looked for
    retry_at: float = 0.0  # a failed decode is tried again from then


class LiveFrames(collections.abc.Sequence):
    """The frames of a folder being written, in the order they are taken.

    A growing source for :func:`~napari_paperstrain.workflow.iter_run`: ``len`` is the
    number of frames known complete so far; ``frames[0]`` waits for the first; the rest
    come through :meth:`follow`, which waits for each next frame and ends after
    :meth:`stop` (or the idle timeout) once the frames complete by then are handed out.

    Parameters
    ----------
    folder : path-like
        The folder the camera writes into (made if missing).
    raw_route : {"auto", "linear", "mosaic", "balanced", "bayer2x2"}
        As for a :class:`~napari_paperstrain.engine.io.FrameSequence`: ``"auto"`` is
        decided on the first frame.
    settle_s : float
        How long a file's size and time must stay unchanged before it is read.
    unreadable_s : float
        How long a file that keeps failing to decode is retried before it is left out.
    idle_timeout_s : float, optional
        Stop when no new frame has completed for this long (None: only :meth:`stop`).
    poll_s : float
        Seconds between looks at the folder.
    ahead : int
        Frames decoded ahead of the tracking at most.
    on_warning : callable, optional
        ``on_warning(message)`` for a file left out (one line each); default: kept in
        :attr:`warnings` only.
    """

    growing = True

    def __init__(
        self,
        folder: str | os.PathLike[str],
        raw_route: str = "auto",
        *,
        settle_s: float = 0.15,
        unreadable_s: float = 2.0,
        idle_timeout_s: float | None = None,
        poll_s: float = 0.03,
        ahead: int = 2,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self._route = raw_route
        self.settle_s, self.unreadable_s, self.poll_s = settle_s, unreadable_s, poll_s
        self.idle_timeout_s = idle_timeout_s
        self.ahead = max(1, int(ahead))
        self._on_warning = on_warning
        self.warnings: list[str] = []
        self._seen: dict[Path, _Seen] = {}
        self._queue: collections.deque[tuple[Path, np.ndarray]] = collections.deque()
        self._taken: list[Path] = []
        self._kind: str | None = None  # "raw" or "image", from the first frame
        self._shape: tuple[int, int] | None = None
        self._cond = threading.Condition()
        self._stopping = threading.Event()
        self._ended = False
        self._error: BaseException | None = None
        self._last_new = time.monotonic()
        self.stop_reason: str | None = None
        self._cache: tuple[int, np.ndarray] | None = None
        for name in ("tifffile", "imageio", "PIL"):
            if _QUIET not in logging.getLogger(name).filters:
                logging.getLogger(name).addFilter(_QUIET)
        self._thread = threading.Thread(target=self._run, name=_THREAD, daemon=True)
        self._thread.start()

    # -- the sequence -----------------------------------------------------------------

    @property
    def paths(self) -> tuple[Path, ...]:
        """The files handed out, in order (the sequence's files once it has ended)."""
        with self._cond:
            return tuple(self._taken)

    @property
    def names(self) -> list[str]:
        """The names of :attr:`paths`."""
        return [p.name for p in self.paths]

    @property
    def raw_route(self) -> str:
        """How RAW files are decoded (``"auto"`` until the first frame is read)."""
        return self._route

    @property
    def frame_shape(self) -> tuple[int, int]:
        """(M, N) of the first frame (waits for it)."""
        self[0]
        assert self._shape is not None
        return self._shape

    @property
    def final_paths(self) -> list[Path]:
        """The frame files complete and readable, in ``analyze``'s order (by name): the
        sequence the final results are of, late files included."""
        with self._cond:
            late = [p for p, s in self._seen.items() if s.state == "late"]
            return sorted([*self._taken, *late], key=natural_sort_key)

    @property
    def ended(self) -> bool:
        """Whether every frame has been handed out and no more will come."""
        with self._cond:
            return self._ended and not self._queue

    def __len__(self) -> int:
        with self._cond:
            pending = sum(s.state in ("ready", "queued") for s in self._seen.values())
            return len(self._taken) + pending

    def __getitem__(self, index):
        if isinstance(index, slice):
            raise TypeError("a live sequence cannot be sliced; use its paths")
        i = int(index)
        if i == 0 and not self._taken:
            frame = next(self.follow(0), None)
            if frame is None:
                self._raise_error()
                raise FrameError(
                    f"no frame arrived in {self.folder} ({self.stop_reason}); check that the "
                    "camera writes into this folder",
                    self.folder,
                )
            self._cache = (0, frame)
            return frame
        if self._cache is not None and self._cache[0] == i:
            return self._cache[1]
        path = self.paths[i]  # a frame handed out before: read again
        frame = read_frame(path, self._route)  # type: ignore[arg-type]
        frame.flags.writeable = False
        self._cache = (i, frame)
        return frame

    def follow(self, start: int) -> Iterator[np.ndarray]:
        """Frames ``start``, ``start + 1``, ... as they complete; ends after :meth:`stop`.

        Parameters
        ----------
        start : int
            The index of the first frame wanted: the number handed out so far.

        Yields
        ------
        ndarray of shape (M, N), float32
            Each next frame, read-only.

        Raises
        ------
        ValueError
            ``start`` is not the number of frames handed out so far.
        """
        if start != len(self._taken):
            raise ValueError(f"frames follow in order: {len(self._taken)} handed out, not {start}")
        while True:
            with self._cond:
                while not self._queue and not self._ended and self._error is None:
                    self._cond.wait(0.5)
                if self._error is not None:
                    self._raise_error()
                if not self._queue:
                    return
                path, frame = self._queue.popleft()
                self._taken.append(path)
                self._seen[path].state = "taken"
                self._cond.notify_all()
            yield frame
            del frame

    def completed_at(self, i: int) -> float:
        """When (``time.monotonic``) frame ``i``'s file was found complete."""
        return self._seen[self.paths[i]].completed_at

    def capture_time(self, i: int) -> float | None:
        """Frame ``i``'s capture time (s since 1970, the camera's clock), or None."""
        return self._seen[self.paths[i]].capture_s

    def lag(self) -> tuple[int, float]:
        """How far the tracking is behind: frames complete but not handed out yet, and
        the seconds since the oldest of them completed (0 when caught up)."""
        now = time.monotonic()
        with self._cond:
            waiting = [
                s.completed_at for s in self._seen.values() if s.state in ("ready", "queued")
            ]
        return len(waiting), (now - min(waiting)) if waiting else 0.0

    def stop(self, reason: str = "stopped") -> None:
        """Look at the folder no more: the frames complete by now are still handed out."""
        if self.stop_reason is None:
            self.stop_reason = reason
        self._stopping.set()
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        """Stop, and drop the frames not handed out; wait for the follower thread."""
        self.stop("closed")
        with self._cond:
            self._queue.clear()
            self._ended = True
            self._cond.notify_all()
        self._thread.join(timeout=10)

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        if self._on_warning is not None:
            self._on_warning(message)

    # -- the follower thread ----------------------------------------------------------

    def _run(self) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            while not self._stopping.is_set():
                self._scan()
                self._decode_ready()
                if self.idle_timeout_s is not None and not self._busy():
                    if time.monotonic() - self._last_new >= self.idle_timeout_s:
                        self.stop(f"no new frame for {self.idle_timeout_s:g} s")
                        break
                self._stopping.wait(self.poll_s)
            # Stopped: the files complete by now are still decoded and handed out.
            while self._decode_ready(block=True):
                pass
        except BaseException as exc:  # handed to the consumer, raised where it waits
            self._error = exc
        finally:
            with self._cond:
                self._ended = True
                self._cond.notify_all()

    def _busy(self) -> bool:
        with self._cond:
            return any(s.state in ("ready", "queued") for s in self._seen.values())

    def _scan(self) -> None:
        now = time.monotonic()
        try:
            entries = list(os.scandir(self.folder))
        except OSError:
            return  # a share gone for a moment: look again at the next poll
        for entry in entries:
            name = entry.name
            if name.startswith(".") or os.path.splitext(name)[1].lower() not in _KNOWN:
                continue
            with contextlib.suppress(OSError):  # renamed or removed meanwhile
                if entry.is_file():
                    self._look(self.folder / name, entry.stat(), now)

    def _look(self, path: Path, st: os.stat_result, now: float) -> None:
        """Mark ``path`` ready once its size and time have settled and no lock holds it."""
        stat = (st.st_size, st.st_mtime_ns)
        seen = self._seen.get(path)
        if seen is None or seen.stat != stat:
            if seen is not None and seen.state in ("taken", "queued", "ready"):
                return  # rewritten after it was read: the frame read stays
            # New, or changed (a file left out is looked at again when it changes).
            with self._cond:
                self._seen[path] = seen = _Seen(stat, now)
        # By this process's clock: file times may be seconds coarse (FAT, SMB) or skewed.
        settled = st.st_size > 0 and now - seen.since >= self.settle_s
        if seen.state != "new" or not settled or now < seen.retry_at or _locked(path):
            return
        seen.completed_at = seen.completed_at or now
        with self._cond:
            seen.state = "ready"
        if seen.failed_at is None:
            self._last_new = now
        if not seen.timed:
            seen.timed = True
            with contextlib.suppress(Exception):  # no capture time: ordered by name
                seen.capture_s = read_image_time(path).time_s

    def _next_ready(self) -> Path | None:
        ready = [p for p, s in self._seen.items() if s.state == "ready"]
        if not ready:
            return None
        times = [self._seen[p].capture_s for p in ready]
        if all(t is not None for t in times):
            return min(ready, key=lambda p: (self._seen[p].capture_s, natural_sort_key(p)))
        return min(ready, key=natural_sort_key)

    def _decode_ready(self, block: bool = False) -> bool:
        """Decode ready files while the queue has room; whether any is left to do."""
        while True:
            with self._cond:
                if self._ended and not block:
                    return False
                while block and len(self._queue) >= self.ahead and not self._ended:
                    self._cond.wait(0.5)
                if self._ended or len(self._queue) >= self.ahead:
                    return False
            path = self._next_ready()
            if path is None:
                return False
            self._take(path)

    def _take(self, path: Path) -> None:
        seen = self._seen[path]
        handed = [(p, s) for p, s in self._seen.items() if s.state in ("taken", "queued")]
        # Before a frame handed out already: by capture time where both have one, else by
        # name. The tracking cannot go back for it.
        if seen.capture_s is not None:
            times = [s.capture_s for _, s in handed if s.capture_s is not None]
            late = bool(times) and seen.capture_s < max(times)
        else:
            late = any(natural_sort_key(path) < natural_sort_key(p) for p, _ in handed)
        kind = "raw" if path.suffix.lower() in RAW_EXTENSIONS else "image"
        if self._kind is not None and kind != self._kind:
            seen.state = "skipped"
            self._warn(
                f"{path.name} is {'a camera RAW' if kind == 'raw' else 'an ordinary image'} "
                f"file among {self._kind} frames and is left out (as cameras shooting "
                "RAW+JPEG write); every frame of a sequence needs the same processing"
            )
            return
        try:
            if self._route == "auto":
                route, frame = sequence_route([path])
            else:
                route, frame = self._route, read_frame(path, self._route)  # type: ignore[arg-type]
            if self._shape is not None and frame.shape != self._shape:
                m, n = self._shape
                raise FrameError(
                    f"{path.name}: frame is {frame.shape[0]} x {frame.shape[1]} px (rows x "
                    f"cols) but the first frame is {m} x {n} px",
                    path,
                )
        except FrameError as exc:
            self._unreadable(path, seen, exc)
            return
        if late:
            # Tracked frames cannot be gone back to: the final pass puts it in its place.
            seen.state = "late"
            self._warn(
                f"{path.name} completed after a later frame was tracked: it is left out of "
                "the live view, and the sequence is tracked again in file order at the end"
            )
            return
        self._route, self._kind = route, kind
        if self._shape is None:
            self._shape = frame.shape
        frame.flags.writeable = False
        with self._cond:
            seen.state = "queued"
            self._queue.append((path, frame))
            self._cond.notify_all()

    def _unreadable(self, path: Path, seen: _Seen, exc: FrameError) -> None:
        now = time.monotonic()
        seen.failed_at = seen.failed_at or now
        seen.why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if now - seen.failed_at < self.unreadable_s and not self._stopping.is_set():
            seen.state = "new"  # perhaps still being written in place: read it again
            seen.retry_at = now + 0.2
            return
        seen.state = "skipped"
        self._warn(f"{seen.why}; it is left out (fix or remove it: analyze refuses it)")


def _locked(path: Path) -> bool:
    """Whether ``path`` cannot be opened yet, or its writer holds a lock on it."""
    try:
        with open(path, "rb") as fh:
            if fcntl is not None:
                try:
                    fcntl.flock(fh.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
                except BlockingIOError:
                    return True
                except OSError:
                    return False  # a file system without locks
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
    except OSError:
        return True
    return False


class LiveLog:
    """The testing machine's export while the test runs, read incrementally as it grows.

    The first read parses the file so far with
    :func:`~napari_paperstrain.engine.io.read_machine_log`; each later one parses only the
    complete lines added since (a row half written is left for the next read), under the
    file's own header, and appends them, so that a read costs the new rows only
    (benchmarks/bench_live.py prints both). A chunk that does not read as the same table
    makes the whole file be read again. Reads happen at most every ``min_interval_s`` and
    only when the file has changed.

    Parameters
    ----------
    path : path-like
        The export being written.
    columns : mapping, optional
        As ``read_machine_log``'s ``columns`` (``--log-columns``).
    min_interval_s : float
        Least time between two reads.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        columns: dict[str, str | int] | None = None,
        *,
        min_interval_s: float = 0.5,
    ) -> None:
        self.path, self.columns = Path(path), columns
        self.min_interval_s = min_interval_s
        self.log: MachineLog | None = None
        self.error: str | None = None
        self.read_s = 0.0  # how long the last read took
        self._stat: tuple[int, int] | None = None
        self._read_at = -np.inf
        self._header = b""  # the lines above the table
        self._done = 0  # bytes of complete lines read

    def read(self, *, now: bool = False) -> MachineLog | None:
        """The log so far (read on when it changed and ``min_interval_s`` has passed, or
        ``now``); None while the file is missing or holds no table yet (:attr:`error`
        says why)."""
        if not now and time.monotonic() - self._read_at < self.min_interval_s:
            return self.log
        try:
            st = self.path.stat()
        except OSError:
            self.error = f"{self.path.name} does not exist yet"
            return self.log
        if (st.st_size, st.st_mtime_ns) == self._stat:
            return self.log
        self._read_at, t0 = time.monotonic(), time.perf_counter()
        try:
            with open(self.path, "rb") as fh:
                if self.log is not None and st.st_size >= self._done:
                    fh.seek(self._done)
                    new = fh.read()
                else:  # the first read, or a file written anew
                    self.log, self._done, new = None, 0, fh.read()
        except OSError as exc:
            self.error = f"{self.path.name}: {exc.strerror or exc}"
            return self.log
        new = new[: new.rfind(b"\n") + 1]  # complete lines only
        if new:
            self._add(new)
        self._stat = (st.st_size, st.st_mtime_ns)
        self.read_s = time.perf_counter() - t0
        return self.log

    def _parse(self, data: bytes) -> MachineLog | None:
        with tempfile.TemporaryDirectory(prefix="paperstrain-log-") as tmp:
            part = Path(tmp) / self.path.name
            part.write_bytes(data)
            try:
                return read_machine_log(part, columns=self.columns)
            except MachineError as exc:  # too few lines yet, or a chunk of another table
                self.error = str(exc).splitlines()[0]
                return None

    def _add(self, new: bytes) -> None:
        if self.log is not None:
            chunk = self._parse(self._header + new)
            if chunk is not None and chunk.columns == self.log.columns:
                self.log = _joined(self.log, chunk)
                self._done += len(new)
                self.error = None
                return
            self.log, self._done = None, 0  # read the whole file again
            with open(self.path, "rb") as fh:
                new = fh.read()
            new = new[: new.rfind(b"\n") + 1]
        log = self._parse(new)
        if log is None:
            return
        # The table is the file's last lines (the export grows at its end): above them,
        # the header that every later chunk is read under.
        lines = new.splitlines(keepends=True)
        self._header = b"".join(lines[: max(len(lines) - len(log), 0)])
        self.log, self._done, self.error = log, len(new), None

    def force(self, image_t: float, dt: float) -> float:
        """The force (N) at machine time ``image_t + dt``; NaN until the log reaches it."""
        log = self.read()
        if log is None or not len(log) or np.nanmax(log.time_s) < image_t + dt:
            log = self.read(now=True)  # the frame is newer than the log read: read it again
        if log is None or not len(log):
            return float("nan")
        return float(force_at(np.array([image_t]), dt, log)[0])


def _joined(log: MachineLog, more: MachineLog) -> MachineLog:
    """``log`` with the rows of ``more`` (the same columns) after its own."""
    channels = {
        k: np.concatenate([v, more.channels[k]])
        for k, v in log.channels.items()
        if k in more.channels
    }
    return replace(
        log,
        time_s=np.concatenate([log.time_s, more.time_s]),
        force_n=np.concatenate([log.force_n, more.force_n]),
        crosshead_mm=np.concatenate([log.crosshead_mm, more.crosshead_mm]),
        channels=channels,
    )
