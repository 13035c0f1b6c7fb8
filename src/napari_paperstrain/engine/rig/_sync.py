"""Image times and their synchronisation with the testing machine's log (paper, section 2.5).

Camera and machine keep separate clocks: frame ``i`` taken at image time ``t_i`` is at machine
time ``t_i + dt``, the shift that best matches the moving jaw's displacement seen in the images
to the logged crosshead (Fig. 4b).

Image times: EXIF DateTimeOriginal + SubSecTimeOriginal (+ OffsetTimeOriginal, used only when
every frame has one), else the Digitized tags; never IFD0 DateTime, which editors rewrite (the
gfrp_canon_dslr JPEGs carry one ten days after the test). Pillow reads JPEG and other images;
tifffile's tag reader TIFF and TIFF-based RAW (CR2, NEF, DNG, ARW, ...), with no pixel data
needed. Other RAW (CRW, CR3, RAF...) and TIFF RAW without those tags (KDC) fall back on rawpy's
``raw.other.timestamp``: whole seconds, from whichever date tag LibRaw found.

The shift: a grid over the plausible ``dt`` (step a quarter of the frame interval) finds the
basin of the cost (mean squared jaw - crosshead(t_i + dt) difference after the best offset,
and optionally scale, is removed), then Brent's method refines it within one step. Its
uncertainty is Gauss-Newton's ``s^2 (J^T J)^-1`` (``J``: crosshead velocity at the frames,
offset and scale columns), the cost's curvature: optimistic when residuals are correlated.
Only speed changes (start, stop, a speed switch) fix ``dt``; at constant speed a shift is just
an offset, and the uncertainty is infinite. A shift is *determined* (``SyncResult.determined``)
only when its uncertainty is finite and at most one frame interval and the jaw moves in the
images by more than three times the residual; otherwise ``problem`` says why, and no force
may be taken from the log at that shift.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from napari_paperstrain.engine._errors import SyncError
from napari_paperstrain.engine.io import READ_ERRORS, ImageTime, MachineLog, capture_time


def read_image_time(path: str | os.PathLike[str]) -> ImageTime:
    """The capture time of one image or RAW file (the module docstring says from which tags).

    Parameters
    ----------
    path : path-like
        The image or RAW file.

    Returns
    -------
    ImageTime
        The time, its resolution and offset, and the reader that found it.

    Raises
    ------
    SyncError
        Unreadable file or no capture time in it.
    """
    path = Path(path)
    try:
        found = capture_time(path)
    except READ_ERRORS as exc:
        why = f"cannot read its capture time ({type(exc).__name__}: {exc})"
        raise SyncError(f"{path.name}: {why}; give the frame interval instead", path) from exc
    if found is None:
        why = "no EXIF capture time (DateTimeOriginal)"
        raise SyncError(f"{path.name}: {why}; give the frame interval (--frame-interval)", path)
    return found


def image_times(paths: Sequence[str | os.PathLike[str]], *, origin: str = "first") -> np.ndarray:
    """Capture times of a sequence of images, in seconds.

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        The image files, in sequence order; each file's own capture time is read.
    origin : {'first', 'epoch'}
        Seconds since the first path's capture (negative if a later path was taken earlier),
        or since 1970 (:class:`ImageTime`); UTC only when every frame has a clock offset.

    Returns
    -------
    ndarray (n,) float64
    """
    if not len(paths):
        raise SyncError("no images given; pass the frames whose capture times are needed")
    times = [read_image_time(p) for p in paths]
    utc = all(t.utc_offset_s is not None for t in times)
    t = np.array([t.time_s - (t.utc_offset_s if utc else 0.0) for t in times])
    return t - t[0] if origin == "first" else t


def frame_times(n: int, interval_s: float, start_s: float = 0.0) -> np.ndarray:
    """``start_s + interval_s * arange(n)``: frame times (s) for images without EXIF times.

    Parameters
    ----------
    n : int
        Number of frames.
    interval_s : float
        Seconds between frames, positive.
    start_s : float, optional
        Time of the first frame.

    Returns
    -------
    ndarray of shape (n,)
        The times, s.

    Raises
    ------
    SyncError
        An interval that is not a positive number.
    """
    if not (n >= 0 and np.isfinite(interval_s) and interval_s > 0):
        raise SyncError(f"frame interval {interval_s!r} s is not positive; give it in seconds")
    return start_s + interval_s * np.arange(n, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class SyncResult:
    """The time shift between images and machine log: image time + ``dt`` = machine time.

    Attributes
    ----------
    dt, dt_uncertainty : float
        The shift and its standard uncertainty (s); ``inf`` when the motion cannot fix it.
    residual_rms_mm, n_used : float, int
        RMS of ``jaw - (scale * crosshead(t + dt) + offset_mm)`` over the ``n_used`` frames.
    offset_mm, scale : float
        The fitted offset, and scale (1 unless fitted).
    used, residual_mm : ndarray (n,)
        Frames used, and their residuals (NaN where not used).
    grid_dt, grid_rms_mm : ndarray
        The coarse search: RMS residual against dt (inf where too few frames overlap).
    problem : str or None
        Why the shift is not determined (module docstring); None when it is.
    """

    dt: float
    dt_uncertainty: float
    residual_rms_mm: float
    n_used: int
    offset_mm: float
    scale: float
    used: np.ndarray
    residual_mm: np.ndarray
    grid_dt: np.ndarray
    grid_rms_mm: np.ndarray
    problem: str | None = None

    @property
    def determined(self) -> bool:
        """Whether the shift is known well enough to take forces at it."""
        return self.problem is None


def _monotonic(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite samples sorted by time, first of equal times kept, as np.interp needs."""
    t, values = np.asarray(t, dtype=np.float64), np.asarray(values, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(values)
    t_unique, first = np.unique(t[ok], return_index=True)
    return t_unique, values[ok][first]


def _ssr(
    y: np.ndarray, m: np.ndarray, use: np.ndarray, fit_scale: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sum of squared residuals of y ~ a m + c over ``use`` (rows of 2-D arrays), n, a, c."""
    n = use.sum(axis=-1)
    w = np.maximum(n, 1)
    my, mm = (use * y).sum(-1) / w, (use * m).sum(-1) / w
    dy, dm = use * (y - my[..., None]), use * (m - mm[..., None])
    syy, smm, sym = (dy * dy).sum(-1), (dm * dm).sum(-1), (dy * dm).sum(-1)
    a = np.where(smm > 0, sym / np.where(smm > 0, smm, 1), 0.0) if fit_scale else 1.0 + 0 * syy
    ssr = syy - 2 * a * sym + a * a * smm
    return np.maximum(ssr, 0.0), n, a, my - a * mm


def find_time_shift(
    image_t: np.ndarray,
    jaw_mm: np.ndarray,
    machine_t: np.ndarray,
    crosshead_mm: np.ndarray,
    *,
    dt_range: tuple[float, float] | None = None,
    step_s: float | None = None,
    fit_scale: bool = False,
    hold_before_start: bool = True,
    min_overlap: float = 0.25,
) -> SyncResult:
    """The shift ``dt`` (image time + dt = machine time) matching jaw motion to the crosshead.

    Parameters
    ----------
    image_t, jaw_mm : ndarray (n,)
        Image times (s; :func:`image_times`, :func:`frame_times`) and the moving jaw's
        displacement seen in the images (mm, any zero; NaN where not tracked).
    machine_t, crosshead_mm : ndarray (m,)
        The log's time (s) and crosshead (mm, any zero).
    dt_range : (float, float), optional
        Plausible shifts; default every shift that overlaps the two records.
    step_s : float, optional
        Coarse grid step; default a quarter of the median frame interval.
    fit_scale : bool
        Also fit a scale (jaw in pixels, or pointing the other way).
    hold_before_start : bool
        Frames before the log's start see its first crosshead value: the machine stood still
        before the test (the camera is started first, section 2.2). Frames after the log's end
        are never used (the machine may stop, return or go on).
    min_overlap : float
        Fraction of the frames that must be used for a shift to count.

    Returns
    -------
    SyncResult
    """
    t, y = np.asarray(image_t, np.float64), np.asarray(jaw_mm, np.float64)
    if t.shape != y.shape or t.ndim != 1:
        raise SyncError(f"image times {t.shape} and jaw displacements {y.shape} differ in shape")
    ok = np.isfinite(t) & np.isfinite(y)
    mt, mx = _monotonic(machine_t, crosshead_mm)
    if ok.sum() < 4 or len(mt) < 2:
        raise SyncError("need 4 or more timed frames with a jaw position and a 2-sample log")
    y0, x0 = y[ok].mean(), mx.mean()  # centred: sums of squares keep their precision
    tk, yk, mx = t[ok], y[ok] - y0, mx - x0
    frame_dt = float(np.median(np.diff(np.sort(tk))))
    step = step_s or (frame_dt / 4 if frame_dt > 0 else float(np.ptp(mt)) / 1000)
    lo, hi = dt_range or (mt[0] - tk.max(), mt[-1] - tk.min())
    step = max(step, (hi - lo) / 20000, 1e-9)  # a bounded grid, whatever the clocks' offset
    grid = np.arange(lo, hi + step / 2, step)
    need = max(4, int(np.ceil(min_overlap * len(tk))))

    def usable(s: np.ndarray) -> np.ndarray:
        return (s <= mt[-1]) & (hold_before_start | (s >= mt[0]))

    cost, rows = np.full(len(grid), np.inf), max(1, 2_000_000 // len(tk))  # memory per chunk
    for k in range(0, len(grid), rows):
        s = grid[k : k + rows, None] + tk
        use = usable(s)
        ssr, n, _, _ = _ssr(yk, np.interp(s, mt, mx), use, fit_scale)
        valid = (n >= need) & ((use & (s >= mt[0])).sum(-1) >= 3)  # some motion in the log
        cost[k : k + len(s)] = np.where(valid, ssr / np.maximum(n, 1), np.inf)
    if not np.isfinite(cost).any():
        raise SyncError(
            "the images and the machine log never overlap enough in time; check that the log "
            "is this test's, or give the time shift (--time-shift) and --frame-interval"
        )
    best = grid[int(np.argmin(cost))]
    # Frames that could cross the log's ends within one step are left out of the refinement,
    # so the cost is smooth there and Brent's method converges.
    fixed = usable(tk + best + step) & usable(tk + best - step)
    fixed = fixed if fixed.sum() >= need else usable(tk + best)

    def refine_cost(d: float) -> float:
        return float(_ssr(yk, np.interp(tk + d, mt, mx), fixed, fit_scale)[0])

    bounds, tol = (best - step, best + step), {"xatol": 1e-4 * step}
    dt = float(minimize_scalar(refine_cost, bounds=bounds, method="bounded", options=tol).x)
    m = np.interp(tk + dt, mt, mx)
    ssr, n, a, c = (float(v) for v in _ssr(yk, m, fixed, fit_scale))
    residual = np.where(fixed, yk - a * m - c, np.nan)
    # Gauss-Newton covariance: J = d(model)/d(dt, offset[, scale]); the curvature of the cost.
    v = (np.interp(tk + dt + step / 2, mt, mx) - np.interp(tk + dt - step / 2, mt, mx)) / step
    J = np.stack([a * v, 0 * v + 1] + ([m] if fit_scale else []), axis=1)[fixed]
    try:
        var = ssr / max(int(n) - J.shape[1], 1) * np.linalg.inv(J.T @ J)[0, 0]
    except np.linalg.LinAlgError:  # constant speed: the shift is only an offset
        var = np.inf
    full_used, full_res = np.zeros(t.shape, bool), np.full(t.shape, np.nan)
    full_used[ok], full_res[ok] = fixed, residual
    unc = float(np.sqrt(var)) if var >= 0 else np.inf
    rms, offset = float(np.sqrt(ssr / n)), c + y0 - a * x0
    problem = _undetermined(unc, frame_dt, abs(a) * float(np.ptp(m[fixed])), rms)
    return SyncResult(dt, unc, rms, int(n), offset, a, full_used, full_res, grid, np.sqrt(cost),
                      problem)  # fmt: skip


def _undetermined(unc: float, frame_dt: float, motion_mm: float, rms_mm: float) -> str | None:
    """Why a shift is not determined (None: it is); ``motion_mm`` the fitted jaw's range."""
    if not motion_mm > 3 * rms_mm:
        return (
            f"the jaw moves {motion_mm * 1000:.3g} um in the images, within 3 x the residual "
            f"({rms_mm * 1000:.3g} um): mark the plate on the moving jaw with --moving-plate"
        )
    if not np.isfinite(unc):
        return (
            "the crosshead moves at one speed over the frames (no start, stop or speed "
            "change to match), so a shift is only an offset"
        )
    if frame_dt > 0 and unc > frame_dt:
        return f"its uncertainty {unc:.3g} s exceeds the frame interval ({frame_dt:.3g} s)"
    return None


def machine_at(
    image_t: np.ndarray, dt: float | SyncResult, machine_t: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """A log channel at machine times ``image_t + dt`` (dt: float or SyncResult), linearly
    interpolated; NaN for frames outside the log.

    Parameters
    ----------
    image_t : ndarray of shape (F,)
        Image times (s).
    dt : float or SyncResult
        Image time + ``dt`` = machine time.
    machine_t : ndarray of shape (T,)
        The log's times (s).
    values : ndarray of shape (T,)
        The channel at those times.

    Returns
    -------
    ndarray of shape (F,)
        The channel per frame.
    """
    shift = dt.dt if isinstance(dt, SyncResult) else float(dt)
    mt, mv = _monotonic(machine_t, values)
    return np.interp(np.asarray(image_t, np.float64) + shift, mt, mv, left=np.nan, right=np.nan)


def force_at(image_t: np.ndarray, dt: float | SyncResult, log: MachineLog) -> np.ndarray:
    """The machine force (N) at each frame: :func:`machine_at` of ``log.force_n``.

    Parameters
    ----------
    image_t : ndarray of shape (F,)
        Image times (s).
    dt : float or SyncResult
        Image time + ``dt`` = machine time.
    log : MachineLog
        The machine's log.

    Returns
    -------
    ndarray of shape (F,)
        Force (N) per frame; NaN outside the log.
    """
    return machine_at(image_t, dt, log.time_s, log.force_n)
