"""The live preview's computation, free of Qt: it runs in a worker thread.

:func:`compute_preview` takes a frozen :class:`PreviewRequest` (everything the GUI knew
when the controls last moved) and returns a :class:`PreviewResult`; it never touches a
layer or a widget, so the tune widget can run it in napari's ``thread_worker`` and apply
the result on the GUI thread, or drop it if a newer request has been made meanwhile.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine import FrameError, Parameters, setup_first_frame
from napari_paperstrain.engine.detect import detect_dots
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.project import estimate_parameters

if TYPE_CHECKING:
    from napari_paperstrain.engine import FirstFrame

__all__ = ["FrameCache", "PreviewRequest", "PreviewResult", "compute_preview"]


class FrameCache:
    """Frame 0 and the last other frame read, so that moving a slider decodes nothing.

    Reading a frame of a lazy stack decodes its file (about a second for a large RAW
    file); the preview reads the same one or two frames over and over while the user
    drags a slider. Frame 0 is kept because the grid preview always uses it.

    Parameters
    ----------
    frames : sequence of ndarray
        The engine's view of an image layer (e.g. ``LayerFrames``); it is re-read
        whenever a different sequence object is passed to :meth:`get`.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._source: object = None
        self._frames: dict[int, np.ndarray] = {}

    def get(self, frames: Sequence[np.ndarray], source: object, index: int) -> np.ndarray:
        """Frame ``index`` of ``frames``; ``source`` identifies the data (e.g. a layer's)."""
        with self._lock:
            if source is not self._source:
                self._source, self._frames = source, {}
            frame = self._frames.get(index)
        if frame is None:
            frame = frames[index]
            with self._lock:
                if source is self._source:
                    others = [k for k in self._frames if k not in (0, index)]
                    for k in others:
                        del self._frames[k]
                    self._frames[index] = frame
        return frame


@dataclass(frozen=True, eq=False)
class PreviewRequest:
    """What one preview computes, captured on the GUI thread.

    Attributes
    ----------
    serial : int
        Increases with every request: a result is shown only if it answers the latest.
    frames : sequence of ndarray
        The frames of the image layer.
    source : object
        The layer's data, identifying the frames for :class:`FrameCache`.
    index : int
        The frame shown, whose maxima are previewed.
    corners : ndarray of shape (4, 2)
        ROI corners (row, col) on frame 0.
    params : Parameters
        As in the controls; ``None`` values are estimated from frame 0.
    corrections : Corrections
    grid_key : tuple or None
        Identifies the frame-0 grid these inputs give; None when the grid on screen is
        already that one (only the maxima are computed then).
    """

    serial: int
    frames: Sequence[np.ndarray]
    source: object
    index: int
    corners: np.ndarray
    params: Parameters
    corrections: Corrections = field(default_factory=Corrections)
    grid_key: tuple | None = None


@dataclass(frozen=True, eq=False)
class PreviewResult:
    """The answer to a :class:`PreviewRequest`.

    Attributes
    ----------
    request : PreviewRequest
    maxima : ndarray of shape (K, 2) or None
        Local maxima (row, col) above the threshold in the ROI of frame ``index``; None
        when they could not be computed (they are kept when only the grid failed).
    first : FirstFrame or None
        The frame-0 grid, when it was computed (``request.grid_key`` not None).
    estimated : Parameters or None
        The parameters with the engine's estimates in place of ``None``; set only when
        ``request.params`` had ``None`` values (nothing else is computed then).
    error : str
        Why the preview failed (an engine ``ValueError``: ROI off the dots, ...), or "".
    unreadable : bool
        The frame shown could not be read (a damaged file): napari showed it blank and
        warned already, naming the file.
    seconds : float
        Time spent computing.
    """

    request: PreviewRequest
    maxima: np.ndarray | None = None
    first: FirstFrame | None = None
    estimated: Parameters | None = None
    error: str = ""
    seconds: float = 0.0
    unreadable: bool = False


def _estimate(frame0: np.ndarray, request: PreviewRequest) -> Parameters:
    # The rule `paperstrain project new --estimate` applies too: the two agree.
    return estimate_parameters(frame0, request.corners, request.params, request.corrections)


def compute_preview(request: PreviewRequest, cache: FrameCache) -> PreviewResult:
    """Detect the maxima in the ROI of the frame shown, then assign the frame-0 grid.

    Parameters
    ----------
    request : PreviewRequest
    cache : FrameCache
        Frames read by earlier previews.

    Returns
    -------
    PreviewResult
        Engine errors (``ValueError``) are returned in ``error``, not raised, so that
        they are dropped with the result when the request is stale.
    """
    t0 = time.perf_counter()
    p = request.params
    try:
        frame0 = cache.get(request.frames, request.source, 0)
        if None in (p.res_px_per_mm, p.dot_mm, p.threshold):
            # The controls must show the estimates first: the preview and the tracking
            # then use the values on screen, as the CLI would be given them.
            estimated = _estimate(frame0, request)
            return PreviewResult(request, estimated=estimated, seconds=time.perf_counter() - t0)
        image = cache.get(request.frames, request.source, request.index)
        pitch_px = p.res_px_per_mm * p.pitch_mm
        lo = request.corners.min(axis=0) - pitch_px
        hi = request.corners.max(axis=0) + pitch_px
        det = detect_dots(
            image, p.res_px_per_mm, p.dot_mm, pitch_mm=p.pitch_mm, threshold=p.threshold,
            bbox=(*lo, *hi),
        )  # fmt: skip
    except FrameError as exc:
        unreadable = request.index != 0  # frame 0 is read when the frames are opened
        return PreviewResult(
            request, error=str(exc), seconds=time.perf_counter() - t0, unreadable=unreadable
        )
    except ValueError as exc:
        return PreviewResult(request, error=str(exc), seconds=time.perf_counter() - t0)
    maxima = det.maxima.astype(float).reshape(-1, 2)
    first, error = None, ""
    if request.grid_key is not None:
        # The maxima are shown even when the grid fails: they show the user why.
        try:
            first = setup_first_frame(frame0, request.corners, p, request.corrections)
        except ValueError as exc:
            error = str(exc)
    return PreviewResult(request, maxima, first, error=error, seconds=time.perf_counter() - t0)
