"""Tensile properties as PN-EN ISO 1924-2 reports them, from synchronised force and strain.

Inputs are samples of force and the optical mean strain in the tensile direction
(``mean_strain_y``, a fraction, zero at the first frame). For a test these are the machine
log's own samples (:func:`strain_on_log`): force, crosshead and their maximum at the log's
rate, the strain of the images interpolated onto the log's samples, so that the properties
do not depend on the frame rate (taking the force at the frames' times instead gives TEA
-2.7 %, stretch at break -1.6 % and F_max -0.6 % at one frame a second on a paper-like
curve, tests/engine/rig/test_tensile_rate.py).
With ``b`` the width, ``d`` the thickness and ``l`` the clamp length (initial test length):

- tensile strength ``F_max / b`` in kN/m (N/mm);
- break: by default the point of maximum force, as paper testers evaluate ISO 1924-2 (and as
  testXpert's "Dehnung bei Fmax"); ``break_drop=f`` takes instead the last sample before the
  force first falls below ``f * F_max`` after its maximum (the rupture);
- stretch at break ``100 * strain[break]`` (%) from the optical strain, and
  ``100 * (crosshead[break] - crosshead[0]) / l`` from the crosshead when it is given;
- tensile energy absorption ``TEA = integral(F d(delta)) / (b l)`` in J/m^2 up to the break
  (trapezoidal rule). Optically the elongation is ``delta = strain * l``: the measured region's
  strain is taken for the whole free length (the gauge length is the clamp length), so ``l``
  cancels and ``TEA = 1000 * integral(F d strain) / b`` (N/mm to J/m^2). Energy spent before the
  first frame (the pre-load) is not included;
- tensile stiffness: the maximum slope of ``F / b`` against strain (kN/m), a least-squares line
  over every ``window`` consecutive samples up to the break; modulus = stiffness / ``d`` (MPa,
  since kN/m / mm = MPa);
- with the grammage ``g``: tensile index ``1000 * strength / g`` (N m/g), TEA index ``TEA / g``
  (J/g) and tensile stiffness index ``stiffness / g`` (kN m/g = MN m/kg).

Samples where the force or strain (or the crosshead) is NaN, e.g. frames outside the machine
log, are left out; indices refer to the arrays as given.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from napari_paperstrain.engine._errors import TensileError


@dataclass(frozen=True)
class TensileProperties:
    """ISO 1924-2 results of one test (None where an input needed for it was not given).

    Attributes
    ----------
    max_force_n, tensile_strength_kn_m : float
        Maximum force and tensile strength (force per width).
    tensile_strength_mpa : float or None
        Maximum stress, needs the thickness.
    break_index : int
        Index (into the inputs) of the sample taken as the break.
    stretch_at_break_pct, stretch_at_break_crosshead_pct : float, float or None
        Optical and crosshead stretch at break (%).
    elongation_at_break_mm : float or None
        ``strain[break] * clamp length``.
    tea_j_m2, tea_crosshead_j_m2 : float, float or None
        Tensile energy absorption from the optical strain and from the crosshead.
    tensile_stiffness_kn_m : float
        Maximum slope of force/width against strain.
    stiffness_window : tuple of int
        ``(first, last)`` input indices of the window where that slope was found.
    modulus_mpa : float or None
        Tensile stiffness / thickness.
    tensile_index_nm_g, tea_index_j_g, stiffness_index_knm_g : float or None
        Divided by the grammage.
    break_force_n : float
        The force at the break sample.
    break_time_s : float or None
        Machine time of the break (:func:`strain_on_log`'s samples; None for plain inputs).
    samples : int
        Samples used (force and strain both finite).
    """

    max_force_n: float
    tensile_strength_kn_m: float
    tensile_strength_mpa: float | None
    break_index: int
    stretch_at_break_pct: float
    stretch_at_break_crosshead_pct: float | None
    elongation_at_break_mm: float | None
    tea_j_m2: float
    tea_crosshead_j_m2: float | None
    tensile_stiffness_kn_m: float
    stiffness_window: tuple[int, int]
    modulus_mpa: float | None
    tensile_index_nm_g: float | None
    tea_index_j_g: float | None
    stiffness_index_knm_g: float | None
    break_force_n: float | None = None
    break_time_s: float | None = None
    samples: int | None = None


def tensile_stress_mpa(
    force_n: np.ndarray | float, width_mm: float, thickness_mm: float
) -> np.ndarray:
    """Engineering stress ``F / (b d)`` in MPa (N/mm^2) on the initial cross-section.

    Parameters
    ----------
    force_n : array_like
        Force in N.
    width_mm, thickness_mm : float
        Positive.

    Returns
    -------
    ndarray
        Stress in MPa, the shape of ``force_n``.
    """
    _positive(width=width_mm, thickness=thickness_mm)
    return np.asarray(force_n, dtype=np.float64) / (width_mm * thickness_mm)


def _positive(**values: float | None) -> None:
    for name, value in values.items():
        if value is not None and not (np.isfinite(value) and value > 0):
            raise TensileError(f"{name} {value!r} is not a positive number; check the inputs")


def _trapz(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum((y[1:] + y[:-1]) * np.diff(x)) / 2) if len(y) > 1 else 0.0


def max_sliding_slope(x: np.ndarray, y: np.ndarray, window: int) -> tuple[float, int]:
    """The largest least-squares slope of y on x over ``window`` consecutive samples.

    Parameters
    ----------
    x, y : ndarray (n,)
        The samples, in order (e.g. strain and force).
    window : int
        At least 2, at most n.

    Returns
    -------
    slope : float
        NaN when x does not vary within any window.
    first : int
        Index of the window's first sample.
    """
    # Centred cumulative sums: each window's slope in O(1) without losing precision.
    xc, yc = x - x.mean(), y - y.mean()
    sums = [np.concatenate(([0.0], np.cumsum(v))) for v in (xc, yc, xc * xc, xc * yc)]
    sx, sy, sxx, sxy = (s[window:] - s[:-window] for s in sums)
    den = window * sxx - sx * sx
    tiny = 1e-12 * max(float(np.max(np.abs(den), initial=0.0)), 1e-300)
    slope = np.where(den > tiny, (window * sxy - sx * sy) / np.where(den > tiny, den, 1), np.nan)
    if np.isnan(slope).all():
        return float("nan"), 0
    first = int(np.nanargmax(slope))
    return float(slope[first]), first


def tensile_properties(
    force_n: np.ndarray,
    strain: np.ndarray,
    width_mm: float,
    thickness_mm: float | None = None,
    clamp_length_mm: float | None = None,
    *,
    crosshead_mm: np.ndarray | None = None,
    window: int | None = None,
    break_drop: float | None = None,
    grammage_g_m2: float | None = None,
) -> TensileProperties:
    """Tensile strength, stretch, TEA, stiffness and modulus (definitions: module docstring).

    Parameters
    ----------
    force_n, strain : ndarray (n,)
        Force per frame (N) and optical strain in the tensile direction (fraction).
    width_mm : float
        Specimen width in mm.
    thickness_mm : float, optional
        For the modulus and the stress.
    clamp_length_mm : float, optional
        Initial test length, for the crosshead stretch and TEA and the elongation.
    crosshead_mm : ndarray (n,), optional
        Crosshead travel at the same samples (any zero: its first sample is the start).
    window : int, optional
        Samples per stiffness line; default max(5, a tenth of the samples up to the break).
    break_drop : float, optional
        In (0, 1): take the break where the force falls below this fraction of its maximum.
    grammage_g_m2 : float, optional
        For the indices.

    Returns
    -------
    TensileProperties

    Raises
    ------
    TensileError
        Inconsistent lengths, fewer than 3 usable samples, no positive force, or bad sizes.
    """
    _positive(width=width_mm, thickness=thickness_mm, clamp_length=clamp_length_mm)
    _positive(grammage=grammage_g_m2)
    force, eps = np.asarray(force_n, np.float64), np.asarray(strain, np.float64)
    cross = None if crosshead_mm is None else np.asarray(crosshead_mm, np.float64)
    shapes = [a.shape for a in (force, eps, cross) if a is not None]
    if force.ndim != 1 or len(set(shapes)) > 1:
        raise TensileError(
            f"force, strain (and crosshead) shapes {shapes}: give 1-D, equal lengths"
        )
    keep = np.isfinite(force) & np.isfinite(eps) & (True if cross is None else np.isfinite(cross))
    index = np.flatnonzero(keep)
    if len(index) < 3:
        raise TensileError(f"only {len(index)} samples have both force and strain; need 3 or more")
    force, eps = force[keep], eps[keep]
    peak = int(np.argmax(force))
    if force[peak] <= 0:
        raise TensileError("the force is never positive; check the sign and the synchronisation")
    brk = peak
    if break_drop is not None:
        if not 0 < break_drop < 1:
            raise TensileError(f"break_drop {break_drop!r} is not a fraction in (0, 1)")
        below = np.flatnonzero(force[peak:] < break_drop * force[peak])
        brk = peak + int(below[0]) - 1 if len(below) else len(force) - 1
    per_width = force[: brk + 1] / width_mm  # N/mm = kN/m
    n_fit = brk + 1
    w = int(window) if window is not None else max(5, n_fit // 10)
    w = min(max(w, 2), n_fit)
    stiffness, first = max_sliding_slope(eps[:n_fit], per_width, w) if n_fit >= 2 else (np.nan, 0)
    tea = 1000.0 * _trapz(force[: brk + 1], eps[: brk + 1]) / width_mm
    strength = float(force[peak] / width_mm)
    stretch_x = tea_x = None
    if cross is not None and clamp_length_mm is not None:
        travel = cross[keep] - cross[keep][0]
        stretch_x = float(100.0 * travel[brk] / clamp_length_mm)
        tea_x = 1000.0 * _trapz(force[: brk + 1], travel[: brk + 1]) / (width_mm * clamp_length_mm)
    g = grammage_g_m2
    return TensileProperties(
        max_force_n=float(force[peak]),
        tensile_strength_kn_m=strength,
        tensile_strength_mpa=None if thickness_mm is None else strength / thickness_mm,
        break_index=int(index[brk]),
        stretch_at_break_pct=float(100.0 * eps[brk]),
        stretch_at_break_crosshead_pct=stretch_x,
        elongation_at_break_mm=None
        if clamp_length_mm is None
        else float(eps[brk] * clamp_length_mm),
        tea_j_m2=tea,
        tea_crosshead_j_m2=tea_x,
        tensile_stiffness_kn_m=float(stiffness),
        stiffness_window=(int(index[first]), int(index[first + w - 1])),
        modulus_mpa=None if thickness_mm is None else float(stiffness) / thickness_mm,
        tensile_index_nm_g=None if g is None else 1000.0 * strength / g,
        tea_index_j_g=None if g is None else tea / g,
        stiffness_index_knm_g=None if g is None else float(stiffness) / g,
        break_force_n=float(force[brk]),
        samples=len(index),
    )


def strain_on_log(
    image_t: np.ndarray,
    strain: np.ndarray,
    dt: float,
    machine_t: np.ndarray,
    crosshead_mm: np.ndarray | None = None,
) -> np.ndarray:
    """The optical strain at each log sample, interpolated between the frames; NaN outside.

    Between two frames the strain follows the crosshead far more closely than time (the
    motion starts, stops or changes speed between frames; a line in time would put the
    start's kink in the wrong place and raise the stiffness by 5 % at 1 frame a second). So
    where the crosshead never runs back over the frames' span the strain is interpolated
    along the crosshead travel, ties (the crosshead at rest) broken by time; else along time.

    Parameters
    ----------
    image_t, strain : ndarray (F,)
        Image times (s) and the strain per frame (NaN where not measured: left out).
    dt : float
        Image time + ``dt`` = machine time.
    machine_t : ndarray (n,)
        The log's times (s), increasing.
    crosshead_mm : ndarray (n,), optional
        The log's crosshead at those times.

    Returns
    -------
    ndarray (n,)
        NaN for log samples before the first or after the last measured frame.
    """
    t = np.asarray(image_t, np.float64) + float(dt)
    e = np.asarray(strain, np.float64)
    mt = np.asarray(machine_t, np.float64)
    ok = np.isfinite(t) & np.isfinite(e)
    out = np.full(mt.shape, np.nan)
    if ok.sum() < 2:
        return out
    order = np.argsort(t[ok], kind="stable")
    tf, ef = t[ok][order], e[ok][order]
    inside = (mt >= tf[0]) & (mt <= tf[-1])
    axis_log, axis_frames = mt, tf
    if crosshead_mm is not None and inside.sum() >= 2:
        cross = np.asarray(crosshead_mm, np.float64)
        span = cross[inside]
        if np.isfinite(span).all() and np.all(np.diff(span) >= 0) and np.ptp(span) > 0:
            # Time as a tie-breaker far below the crosshead's resolution: ordered, not moved.
            tie = 1e-9 * np.ptp(span) / max(float(np.ptp(mt[inside])), 1e-300)
            axis_log = cross + tie * mt
            axis_frames = np.interp(tf, mt[inside], axis_log[inside])
    out[inside] = np.interp(axis_log[inside], axis_frames, ef)
    return out


def log_tensile_properties(
    image_t: np.ndarray,
    strain: np.ndarray,
    dt: float,
    machine_t: np.ndarray,
    force_n: np.ndarray,
    width_mm: float,
    thickness_mm: float | None = None,
    clamp_length_mm: float | None = None,
    *,
    crosshead_mm: np.ndarray | None = None,
    **options: float | int | None,
) -> TensileProperties:
    """:func:`tensile_properties` over the log's samples within the frames' span.

    Force and crosshead at the log's own rate, the strain per frame interpolated onto the
    log's samples (:func:`strain_on_log`, along the crosshead when it is given);
    ``break_index`` and ``stiffness_window`` index the log's samples in time order,
    ``break_time_s`` is the machine time of the break. Without ``window`` the stiffness
    lines span a tenth of the time up to the break (the samples resampled at the log's
    median interval: logs sample unevenly).

    Parameters
    ----------
    image_t, strain : ndarray (F,)
        Image times (s) and the optical strain per frame.
    dt : float
        Image time + ``dt`` = machine time.
    machine_t, force_n : ndarray (n,)
        The log's time (s) and force (N).
    width_mm, thickness_mm, clamp_length_mm, crosshead_mm, **options
        As :func:`tensile_properties` (``crosshead_mm`` one per log sample).

    Returns
    -------
    TensileProperties
    """
    mt = np.asarray(machine_t, np.float64)
    order = np.argsort(mt, kind="stable")
    mt = mt[order]
    cross = None if crosshead_mm is None else np.asarray(crosshead_mm, np.float64)[order]
    eps = strain_on_log(image_t, strain, dt, mt, cross)
    force = np.asarray(force_n, np.float64)[order]
    p = tensile_properties(
        force, eps, width_mm, thickness_mm, clamp_length_mm, crosshead_mm=cross, **options
    )
    p = replace(p, break_time_s=float(mt[p.break_index]))
    if options.get("window") is not None:
        return p
    return _stiffness_in_time(p, mt, force, eps, width_mm, thickness_mm, options)


def _stiffness_in_time(
    p: TensileProperties,
    mt: np.ndarray,
    force: np.ndarray,
    eps: np.ndarray,
    width_mm: float,
    thickness_mm: float | None,
    options: dict,
) -> TensileProperties:
    """The stiffness over windows of a tenth of the time up to the break.

    Machines log more samples where the force changes fast (testXpert's film export: 0.07
    to 0.33 s apart), so a tenth of the samples is no fixed stretch of the curve; the
    samples are resampled at the log's median interval for the sliding line alone.
    """
    keep = np.isfinite(force) & np.isfinite(eps) & np.isfinite(mt)
    t, f, e = mt[keep], force[keep], eps[keep]
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    brk_t = p.break_time_s
    if not step > 0 or not brk_t > t[0]:
        return p
    tu = np.arange(t[0], brk_t + step / 2, step)
    if len(tu) < 2:
        return p
    fu, eu = np.interp(tu, t, f), np.interp(tu, t, e)
    w = min(max(5, len(tu) // 10), len(tu))
    stiffness, first = max_sliding_slope(eu, fu / width_mm, w)
    lo, hi = np.searchsorted(mt, [tu[first], tu[first + w - 1]])
    g = options.get("grammage_g_m2")
    return replace(
        p,
        tensile_stiffness_kn_m=float(stiffness),
        stiffness_window=(int(min(lo, len(mt) - 1)), int(min(hi, len(mt) - 1))),
        modulus_mpa=None if thickness_mm is None else float(stiffness) / thickness_mm,
        stiffness_index_knm_g=None if g is None else float(stiffness) / g,
    )
