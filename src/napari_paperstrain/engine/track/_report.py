"""What tracking saw, per marker and per frame: the flags of markers.csv and the report.

:class:`~.track.Tracker` fills a :class:`TrackReport` as it steps; the results write
its flags (``markers.csv``, ``fields.npz``), gaps, re-registrations and break
(``summary.json``). Both are public names of :mod:`.track`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MarkerFlag", "TrackReport"]


class MarkerFlag(enum.IntFlag):
    """Why a marker is invalid, or what happened to it, in one frame (bits of a uint8)."""

    NOT_FOUND = 1  #: no dot within half a pitch of the prediction
    WEAK = 2  #: much fainter than in the first frame: hidden
    ASYMMETRIC = 4  #: its shape changed: a fibre or dust across it
    INCONSISTENT = 8  #: its motion disagrees with all its neighbours'
    RECOVERED = 16  #: found again after a gap
    REREGISTERED = 32  #: the whole grid was re-registered in this frame
    AMBIGUOUS = 64  #: the re-registration could not tell whole-pitch shifts apart
    BROKEN = 128  #: the sample broke at or before this frame


@dataclass
class TrackReport:
    """What happened during tracking, for the summary and the user.

    Attributes
    ----------
    flags : ndarray of shape (F, R, C), uint8
        :class:`MarkerFlag` bits per marker per frame.
    reregistered : list of (frame, (d_row, d_col))
        Frames where the whole grid was re-registered, with the shift found, px.
    gaps : list of (grid_row, grid_col, first_lost_frame, recovered_frame or None)
    break_frame : int or None
        The frame at which the sample broke; tracking ended there.
    paths : list of str
        How each frame was matched: ``"first"`` (frame 0), ``"fast"`` (every tracked
        node refined from its prediction), ``"windows"`` (the nodes seen in the previous
        frame refined from their predictions, the lost ones searched in windows),
        ``"search"`` (the full search, re-registering when needed) or ``"broken"``.
    """

    flags: np.ndarray
    reregistered: list[tuple[int, tuple[float, float]]] = field(default_factory=list)
    gaps: list[tuple[int, int, int, int | None]] = field(default_factory=list)
    break_frame: int | None = None
    paths: list[str] = field(default_factory=lambda: ["first"])

    @property
    def last_valid_frame(self) -> int:
        """The last frame tracked before the break (the last frame without a break)."""
        n = self.flags.shape[0]
        return n - 1 if self.break_frame is None else self.break_frame - 1
