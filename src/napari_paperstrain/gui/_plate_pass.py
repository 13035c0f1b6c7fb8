"""Plates followed while napari tracks the markers, for "Apply to results" to reuse.

``paperstrain analyze`` follows the plates in the frames it reads for the markers; in
napari the plates are applied after the tracking, which used to read every frame again.
When plate regions are drawn before "Track all frames", :class:`PlatePass` follows them
during the tracking (``iter_run``'s ``on_frame``), and the plates step reuses the
result as long as the regions and the board size are those it was made with. A plate
that cannot be followed (a region with no board) does not stop the tracking: the pass is
dropped, and applying the plates reads the frames again and reports the error then.
"""

from __future__ import annotations

import numpy as np

from napari_paperstrain.engine import Analysis
from napari_paperstrain.engine.rig import PlateTracker
from napari_paperstrain.workflow import RigOptions, plate_tracker

__all__ = ["PlatePass"]


def _key(options: RigOptions | None) -> str | None:
    """What the plate tracks depend on: the regions and the board size."""
    if options is None:
        return None
    return repr((options.fixed_region, options.moving_region, options.pattern))


class PlatePass:
    """The plates of ``options`` followed frame by frame in the tracking worker.

    Parameters
    ----------
    options : RigOptions or None
        The plate settings on screen when tracking starts.
    n_frames : int
    """

    def __init__(self, options: RigOptions | None, n_frames: int) -> None:
        self.key = _key(options)
        self.tracker: PlateTracker | None = plate_tracker(options, n_frames)
        self.error: str | None = None
        #: The analysis tracked in the same pass, once it has returned.
        self.analysis: Analysis | None = None

    @property
    def active(self) -> bool:
        """Whether there are plates to follow (regions drawn)."""
        return self.tracker is not None

    def step(self, f: int, image: np.ndarray) -> None:
        """``iter_run``'s ``on_frame``: follow the plates in frame ``f``."""
        if self.tracker is None or self.error is not None:
            return
        try:
            self.tracker.step(f, image)
        except ValueError as exc:  # PlateError: no board there; applying will say so
            self.error = " ".join(str(exc).split())

    def for_run(self, options: RigOptions | None, tracked: Analysis | None) -> PlateTracker | None:
        """The followed plates if they are those of ``options``, followed in every frame
        of the tracking that gave ``tracked``; else None (read the frames again)."""
        t = self.tracker
        if t is None or self.error is not None or not t.complete or _key(options) != self.key:
            return None
        return t if tracked is not None and tracked is self.analysis else None
