"""Reference plates (section 2.5): tracking their corners, motion compensation, jaw travel.

Two rigid plates with a printed chessboard are photographed with the sample, one fixed to
the still jaw and one to the moving jaw. The fixed plate's apparent motion is the camera's
(a drifting tripod) and is removed from the markers; the moving plate gives the jaw
displacement that synchronises the images with the testing machine. The corners themselves
are found by :mod:`._chessboard`. Coordinates are (row, col) px; transforms are
scikit-image ones acting on (row, col) points directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree
from skimage.transform import (
    AffineTransform,
    EuclideanTransform,
    ProjectiveTransform,
    SimilarityTransform,
)

from napari_paperstrain.engine._errors import PlateError
from napari_paperstrain.engine.detect import find_chessboard_corners, refine_corners

__all__ = [
    "PlateTrack",
    "PlateTracker",
    "compensate",
    "find_chessboard_corners",
    "jaw_displacement_mm",
    "plate_motion",
    "refine_corners",
    "track_plate",
    "track_plates",
]


@dataclass(frozen=True)
class PlateTrack:
    """One plate's inner corners through a sequence.

    ``corners`` (F, R, C, 2) (row, col) px, NaN where ``valid`` (F, R, C) is False (a lost
    corner); ``reacquired`` (F,) marks frames where the plate had to be found afresh.

    Attributes
    ----------
    corners : ndarray of shape (F, R, C, 2)
        Inner corners (row, col) px per frame; NaN where lost.
    valid : ndarray of shape (F, R, C), bool
        Whether each corner was found in that frame.
    reacquired : ndarray of shape (F,), bool
        Frames in which the plate was searched afresh.
    """

    corners: np.ndarray
    valid: np.ndarray
    reacquired: np.ndarray

    def motions(self, kind: str = "similarity") -> list:
        """The plate's motion from frame 0 to every frame (:func:`plate_motion`).

        Parameters
        ----------
        kind : {"similarity", "rigid", "affine"}, optional
            The motion fitted (:func:`plate_motion`).

        Returns
        -------
        list of skimage transforms
            One per frame, the identity for frame 0.
        """
        return [plate_motion(self.corners[0], c, kind) for c in self.corners]


def _matrix(transform: ProjectiveTransform | ArrayLike) -> np.ndarray:
    return np.asarray(getattr(transform, "params", transform), dtype=float)


def _reacquire(image: np.ndarray, pred: np.ndarray, side: float) -> np.ndarray | None:
    """The whole plate found afresh near ``pred`` and labelled like it, or None."""
    lo, hi = np.nanmin(pred, axis=(0, 1)) - 2 * side, np.nanmax(pred, axis=(0, 1)) + 2 * side
    try:
        grid = find_chessboard_corners(image, (*lo, *hi), pred.shape[:2])
    except PlateError:
        return None
    # The board's own symmetry leaves the labelling open: take the one nearest the prediction.
    turns = [np.rot90(grid, k) for k in range(4)]
    options = [g for g in turns if g.shape == pred.shape]
    best = min(options, key=lambda g: np.nanmean(np.linalg.norm(g - pred, axis=-1)))
    return best if np.nanmean(np.linalg.norm(best - pred, axis=-1)) < side else None


class _Follower:
    """One plate's corners, frame after frame (:func:`track_plates` says how)."""

    def __init__(
        self,
        image: np.ndarray,
        region: ArrayLike | None,
        pattern: tuple[int, int] | None,
        n_frames: int,
    ) -> None:
        self.first = find_chessboard_corners(image, region, pattern)
        self.ref = self.first.reshape(-1, 2)
        self.side = float(np.median(cKDTree(self.ref).query(self.ref, k=2)[0][:, 1]))
        self.corners = np.full((n_frames, *self.first.shape), np.nan)
        self.corners[0] = self.first
        self.reacquired = np.zeros(n_frames, bool)
        self.history = [np.eye(3)] * 2

    def step(self, f: int, image: np.ndarray) -> None:
        h, ref, side = self.history, self.ref, self.side
        m = h[-1] @ np.linalg.inv(h[-2]) @ h[-1]  # constant velocity
        pred = (ref @ m[:2, :2].T + m[:2, 2]).reshape(self.first.shape)
        pos, ok = refine_corners(image, pred)
        if not ok.all() and (again := _reacquire(image, pred, side)) is not None:
            pos, ok = refine_corners(image, again)
            self.reacquired[f] = True
        motion = _matrix(plate_motion(self.first, pos))
        if np.isfinite(motion).all():
            fitted = ref @ motion[:2, :2].T + motion[:2, 2]
            pos[np.linalg.norm(pos - fitted.reshape(pos.shape), axis=-1) > 0.1 * side] = np.nan
            h.append(motion)
        if f >= len(self.corners):  # a growing sequence: room for as many frames again
            grown = np.full((2 * len(self.corners), *self.first.shape), np.nan)
            grown[: len(self.corners)] = self.corners
            self.corners = grown
            self.reacquired = np.concatenate(
                [self.reacquired, np.zeros(len(self.reacquired), bool)]
            )
        self.corners[f] = pos

    def track(self) -> PlateTrack:
        c = self.corners
        return PlateTrack(c, np.isfinite(c).all(axis=-1), self.reacquired)


class PlateTracker:
    """Several plates followed through a sequence fed one frame at a time, in order.

    The pipeline hands each frame it has decoded to :meth:`step`
    (``iter_analyze(..., on_frame=tracker.step)``), so the plates cost no second read of
    the sequence; :func:`track_plates` feeds it from a sequence of its own.

    Parameters
    ----------
    regions : sequence of array-like
        Each plate's region in frame 0 (:func:`find_chessboard_corners`).
    pattern : (int, int), optional
        The boards' inner corners; the largest board in each region when omitted.
    n_frames : int or None
        The sequence's length; None for a sequence that grows while it is followed (a
        folder a camera writes into): its tracks then hold the frames fed so far.
    names : sequence of str, optional
        What to call each plate in an error (default "plate 1", "plate 2", ...).
    """

    def __init__(
        self,
        regions: Sequence,
        pattern: tuple[int, int] | None = None,
        n_frames: int | None = 1,
        names: Sequence[str] | None = None,
    ) -> None:
        self.growing = n_frames is None
        self.regions, self.pattern = list(regions), pattern
        self.n_frames = 16 if n_frames is None else int(n_frames)
        self.names = list(names or (f"plate {i + 1}" for i in range(len(self.regions))))
        self._followers: list[_Follower] = []
        self._next = 0

    def step(self, f: int, image: np.ndarray) -> None:
        """Find (frame 0) or follow the plates in frame ``f``, given right after ``f - 1``.

        Parameters
        ----------
        f : int
            The frame's index: 0, then each next one in turn.
        image : ndarray of shape (M, N)
            The grey frame.

        Raises
        ------
        ValueError
            A frame fed out of order, or past the sequence's length.
        PlateError
            Frame 0 shows no chessboard in a region (named).
        """
        if f != self._next or (f >= self.n_frames and not self.growing):
            raise ValueError(f"plates fed frame {f}, expected {self._next} of {self.n_frames}")
        if f == 0:
            # Frame 0 is searched whole; the later frames are only read around the corners.
            self._followers = []
            for name, region in zip(self.names, self.regions, strict=True):
                try:
                    self._followers.append(_Follower(image, region, self.pattern, self.n_frames))
                except PlateError as exc:
                    raise PlateError(f"{name}: {exc}") from None
        else:
            for follower in self._followers:
                follower.step(f, image)
        self._next = f + 1

    @property
    def complete(self) -> bool:
        """Whether every frame has been fed."""
        return not self.growing and self._next == self.n_frames

    def tracks(self) -> list[PlateTrack]:
        """One :class:`PlateTrack` per region, in order (frames not fed yet are NaN).

        Returns
        -------
        list of PlateTrack
            In the order of the regions.
        """
        tracks = [follower.track() for follower in self._followers]
        if self.growing:
            n = self._next
            return [PlateTrack(t.corners[:n], t.valid[:n], t.reacquired[:n]) for t in tracks]
        return tracks


def track_plates(
    frames: Sequence[np.ndarray],
    regions: Sequence,
    pattern: tuple[int, int] | None = None,
    names: Sequence[str] | None = None,
) -> list[PlateTrack]:
    """Follow several plates' inner corners through ``frames``, reading each frame once.

    Frame 0: :func:`find_chessboard_corners` in each region (see there for ``pattern``).
    Each later frame starts from the plate's motion extrapolated from the two previous
    frames, re-refines every corner there and flags as lost (NaN, ``valid`` False) those
    that fail, are no chessboard corner or stray from the plate's fitted rigid motion by
    more than a tenth of a square. When corners are lost the plate is searched afresh
    around the prediction, so a jump by a whole square is recovered, not mislabelled.

    Parameters
    ----------
    frames : sequence of ndarray
        Grey frames, in order.
    regions : sequence of array-like
        Each plate in frame 0: a box (r0, c0, r1, c1) or (4, 2) vertices.
    pattern : (int, int), optional
        Inner corners of every plate's board (n_rows, n_cols).
    names : sequence of str, optional
        Each plate's name in the errors.

    Returns
    -------
    list of PlateTrack
        One per region, in order.
    """
    tracker = PlateTracker(regions, pattern, len(frames), names)
    for f in range(len(frames)):
        tracker.step(f, np.asarray(frames[f]))  # one decode for all plates
    return tracker.tracks()


def track_plate(
    frames: Sequence[np.ndarray], region: ArrayLike | None, pattern: tuple[int, int] | None = None
) -> PlateTrack:
    """Follow one plate's inner corners through ``frames`` (:func:`track_plates`).

    Parameters
    ----------
    frames : sequence of ndarray
        Grey frames, in order.
    region : array-like or None
        The plate in frame 0: a box (r0, c0, r1, c1) or (4, 2) vertices; the whole image
        if None.
    pattern : (int, int), optional
        Inner corners (n_rows, n_cols); the largest board in the region when omitted.

    Returns
    -------
    PlateTrack
        The plate's corners through ``frames``.
    """
    return track_plates(frames, [region], pattern)[0]


def _fit(src: np.ndarray, dst: np.ndarray, kind: str) -> np.ndarray:
    """Least-squares 3x3 (row, col) rigid, similarity or affine map taking ``src`` to ``dst``."""
    sm, dm = src.mean(axis=0), dst.mean(axis=0)
    s, d = src - sm, dst - dm
    if kind in ("rigid", "similarity"):
        # A similarity of (row, col) is z -> a z + b for z = row + i col: a is closed-form;
        # the rigid fit keeps its angle only (a camera that turns but does not zoom).
        zs, zd = s[:, 0] + 1j * s[:, 1], d[:, 0] + 1j * d[:, 1]
        a = (zd * zs.conj()).sum() / (np.abs(zs) ** 2).sum()
        a = a / abs(a) if kind == "rigid" else a
        lin = np.array([[a.real, -a.imag], [a.imag, a.real]])
    else:
        lin = np.linalg.lstsq(s, d, rcond=None)[0].T
    m = np.eye(3)
    m[:2, :2], m[:2, 2] = lin, dm - lin @ sm
    return m


def plate_motion(
    ref_corners: ArrayLike, corners: ArrayLike, kind: str = "similarity"
) -> SimilarityTransform | EuclideanTransform | AffineTransform:
    """The plate's motion taking ``ref_corners`` to ``corners``, fitted robustly.

    Parameters
    ----------
    ref_corners, corners : array-like (..., 2)
        The same corners (row, col) in two frames; NaN where lost.
    kind : {"similarity", "rigid", "affine"}
        Rigid: rotation and translation only, when the camera cannot zoom or move along
        its axis; its fit has no scale noise to pass on to the strains.

    Returns
    -------
    skimage.transform.SimilarityTransform, EuclideanTransform or AffineTransform
        Acting on (row, col) points. Least squares, refitted without the corners further
        than ``max(4 x 1.4826 MAD, 0.05 px)`` until stable; all-NaN parameters when
        fewer than 3 corners are common to both frames.
    """
    classes = {"similarity": SimilarityTransform, "rigid": EuclideanTransform}
    if kind not in (*classes, "affine"):
        raise ValueError(f"plate motion kind {kind!r} is unknown; use similarity, rigid or affine")
    cls = classes.get(kind, AffineTransform)
    src = np.asarray(ref_corners, dtype=float).reshape(-1, 2)
    dst = np.asarray(corners, dtype=float).reshape(-1, 2)
    use, m = np.isfinite(src).all(axis=1) & np.isfinite(dst).all(axis=1), np.full((3, 3), np.nan)
    while use.sum() >= 3:
        m = _fit(src[use], dst[use], kind)
        err = np.linalg.norm(src @ m[:2, :2].T + m[:2, 2] - dst, axis=1)
        inlier = use & (err <= max(4 * 1.4826 * np.median(err[use]), 0.05))
        if (inlier == use).all() or inlier.sum() < 3:
            break
        use = inlier
    return cls(matrix=m)


def compensate(
    points: ArrayLike, transforms: ProjectiveTransform | Sequence[ProjectiveTransform] | ArrayLike
) -> np.ndarray:
    """Remove the camera's apparent motion (the fixed plate's) from (row, col) ``points``.

    ``transforms`` is one transform, applied to every point, or one per frame (the fixed
    plate's :meth:`PlateTrack.motions`) with ``points`` (F, ..., 2). Each point goes back to
    where it was seen had the camera not moved since frame 0; NaN stays NaN.

    Parameters
    ----------
    points : array-like of shape (..., 2) or (F, ..., 2)
        Points (row, col) px as seen.
    transforms : transform, (3, 3) array, or sequence of them
        The camera's apparent motion from frame 0: one for all points, or one per frame.

    Returns
    -------
    ndarray
        The points in frame 0's camera, shaped like ``points``.

    Raises
    ------
    ValueError
        A number of transforms other than the number of frames of points.
    """
    pts = np.asarray(points, dtype=float)
    single = hasattr(transforms, "params") or np.ndim(transforms) == 2
    mats = [_matrix(transforms)] if single else [_matrix(t) for t in transforms]
    frames = pts[None] if single else pts
    if len(mats) != len(frames):
        raise ValueError(f"{len(mats)} transforms for {len(frames)} frames of points")
    out = np.empty_like(frames)
    for f, m in enumerate(mats):
        inv = np.linalg.inv(m) if np.isfinite(m).all() else np.full((3, 3), np.nan)
        out[f] = frames[f] @ inv[:2, :2].T + inv[:2, 2]
    return out[0] if single else out


def jaw_displacement_mm(
    track: PlateTrack,
    res_px_per_mm: float | None = None,
    *,
    square_mm: float | None = None,
    fixed: PlateTrack | Sequence[ProjectiveTransform] | None = None,
) -> np.ndarray:
    """The moving plate's displacement from frame 0, (F, 2) (dy, dx) mm per frame.

    The displacement of the plate's centre under its fitted rigid motion, after ``fixed``
    (the fixed plate's :class:`PlateTrack`, or its per-frame transforms) has removed the
    camera's motion. Scale: ``res_px_per_mm``, or ``square_mm`` (the printed square) on
    the plate itself in frame 0, right even when the plate is not in the sample's plane.

    Parameters
    ----------
    track : PlateTrack
        The moving plate's corners through the sequence.
    res_px_per_mm : float, optional
        The scale; else ``square_mm`` on the plate.
    square_mm : float, optional
        The plate's printed square, mm.
    fixed : PlateTrack or sequence of transforms, optional
        The camera's motion, removed first.

    Returns
    -------
    ndarray of shape (F, 2)
        (dy, dx) mm per frame.

    Raises
    ------
    ValueError
        Neither ``res_px_per_mm`` nor ``square_mm``.
    """
    corners = track.corners
    if fixed is not None:
        corners = compensate(corners, fixed.motions() if isinstance(fixed, PlateTrack) else fixed)
    if res_px_per_mm is None:
        if square_mm is None:
            raise ValueError("the jaw displacement needs res_px_per_mm or square_mm")
        steps = [np.linalg.norm(np.diff(corners[0], axis=a), axis=-1) for a in (0, 1)]
        res_px_per_mm = np.nanmean(np.concatenate([s.ravel() for s in steps])) / square_mm
    centre = np.nanmean(corners[0].reshape(-1, 2), axis=0)
    moved = [_matrix(plate_motion(corners[0], c)) for c in corners]
    return np.array([m[:2, :2] @ centre + m[:2, 2] - centre for m in moved]) / res_px_per_mm
