"""Poisson's ratio (eq. 9), its fit against strain (Fig. 6), jaw slip and strain profiles.

The tensile direction is y (the rows of the image), as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PoissonFit",
    "fit_poisson",
    "fit_warning",
    "jaw_slip",
    "mean_strain_noise",
    "poisson_ratio",
    "strain_profiles",
]


def poisson_ratio(mean_x: np.ndarray, mean_y: np.ndarray) -> np.ndarray:
    """Eq. 9: Poisson's ratio of each frame, ``nu(n) = -Sx(n) / Sy(n)``.

    Parameters
    ----------
    mean_x : array-like of shape (F,)
        Mean strain across the sample, Sx(n) (:func:`~.strain.mean_strains` of eps_x), a
        fraction.
    mean_y : array-like of shape (F,)
        Mean strain along the tensile direction (image rows), Sy(n), a fraction.

    Returns
    -------
    ndarray of shape (F,)
        ``-mean_x / mean_y``; NaN where ``mean_y`` is zero (the first frame, whose strain
        is zero by definition) and where either mean is NaN.
    """
    sx, sy = np.asarray(mean_x, float), np.asarray(mean_y, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = -sx / sy
    return np.where(sy != 0, nu, np.nan)


@dataclass(frozen=True)
class PoissonFit:
    """The linear fit ``nu = intercept + slope * Sy`` over the frames used (Fig. 6).

    ``intercept`` is Poisson's ratio extrapolated to zero strain; below the strain the
    markers' scatter resolves there is no fit.

    Attributes
    ----------
    intercept : float
        nu0, Poisson's ratio at zero strain; NaN when there is no fit.
    slope : float
        d nu / d Sy; NaN when there is no fit.
    frames : ndarray of int
        The frames fitted (those of large enough strain).
    r_squared : float
        Coefficient of determination of the fit (1 when nu is the same in every frame).
    intercept_stderr : float
        Standard error of ``intercept``; NaN for a fit on two frames or none.
    sy_resolved : float
        The smallest ``|Sy|`` the markers' scatter resolves in the frame of largest
        ``|Sy|``; NaN when not known.
    """

    intercept: float
    slope: float
    frames: np.ndarray
    r_squared: float
    intercept_stderr: float
    sy_resolved: float = float("nan")


#: Mean strains at or below this are rounding, not strain (1e-9: a thousandth of the
#: smallest strain a dot grid resolves).
MIN_FIT_STRAIN = 1e-9


#: A mean strain resolves from the markers' scatter at this many standard errors: nu
#: divides by Sy, so at 10 its error alone moves nu by a tenth.
RESOLVE_SIGMAS = 10.0


def mean_strain_noise(field: np.ndarray) -> np.ndarray:
    """The standard error of each frame's mean strain, from the scatter of its markers.

    Parameters
    ----------
    field : ndarray of shape (F, R, C)
        A local strain field (eps_y); NaN where a node has no strain.

    Returns
    -------
    ndarray of shape (F,)
        ``std / sqrt(n)`` over the finite values of each frame; NaN with fewer than two.
        Genuine strain gradients count as scatter too, so it errs on the large side.
    """
    flat = np.asarray(field, float).reshape(len(field), -1)
    n = np.isfinite(flat).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dev = flat - np.nanmean(np.where(n[:, None] > 0, flat, 0.0), axis=1)[:, None]
        std = np.sqrt(np.nansum(dev**2, axis=1) / np.maximum(n - 1, 1))
    return np.where(n >= 2, std / np.sqrt(np.maximum(n, 1)), np.nan)


def fit_poisson(
    mean_y: np.ndarray,
    nu: np.ndarray,
    min_strain_fraction: float = 0.3,
    *,
    noise: np.ndarray | None = None,
) -> PoissonFit:
    """Fit nu against the mean tensile strain over the frames of large enough strain.

    Early frames have tiny strains, so ``-Sx/Sy`` divides noise by almost nothing; the
    paper keeps the frames whose strain is at least 30 % of the largest (at break).

    Parameters
    ----------
    mean_y : ndarray of shape (F,)
        Mean tensile strain Sy(n).
    nu : ndarray of shape (F,)
        Poisson's ratio of each frame.
    min_strain_fraction : float
        Keep frames with ``|Sy| >= min_strain_fraction * max |Sy|``.
    noise : ndarray of shape (F,), optional
        The standard error of each frame's Sy (:func:`mean_strain_noise`): only frames
        whose ``|Sy|`` is at least :data:`RESOLVE_SIGMAS` of it are fitted.

    Returns
    -------
    PoissonFit
        NaN coefficients when fewer than two frames qualify, or their strains are all
        equal, or no frame strains by more than :data:`MIN_FIT_STRAIN` (a rigid motion),
        or none resolves from the noise (the same photograph five times).
    """
    sy = np.asarray(mean_y, float)
    nu = np.asarray(nu, float)
    finite = np.isfinite(sy) & np.isfinite(nu)
    if not finite.any():
        return PoissonFit(np.nan, np.nan, np.array([], int), np.nan, np.nan)
    peak = np.nanmax(np.abs(sy[finite]))
    resolved, floor = np.ones_like(finite), np.nan
    if noise is not None:
        noise = np.asarray(noise, float)
        floor = float(RESOLVE_SIGMAS * noise[int(np.nanargmax(np.where(finite, np.abs(sy), -1)))])
        # Unknown noise (too few markers) resolves nothing: the fit would be of noise.
        with np.errstate(invalid="ignore"):
            resolved = np.abs(sy) >= RESOLVE_SIGMAS * noise
    # A rigid motion leaves every base's length as it was: Sy is 0 or a rounding residue
    # (5.6e-17), nu = -Sx/Sy is noise over nothing, and the line through equal strains
    # is undefined (a singular least-squares system). Frames still near zero strain
    # give nu = noise / noise: a confident line through nothing.
    use = finite & resolved & (np.abs(sy) >= min_strain_fraction * peak) & (peak > MIN_FIT_STRAIN)
    frames = np.flatnonzero(use)
    x, y = sy[use], nu[use]
    if len(frames) < 2 or np.ptp(x) <= 1e-9 * peak:
        return PoissonFit(np.nan, np.nan, frames, np.nan, np.nan, floor)
    a = np.stack([np.ones_like(x), x], axis=1)
    (intercept, slope), *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = y - a @ (intercept, slope)
    ss_tot = np.sum((y - y.mean()) ** 2)
    r2 = 1.0 - np.sum(resid**2) / ss_tot if ss_tot > 0 else 1.0
    if len(frames) > 2:
        # pinv: strains distinct by a hair still give a finite (huge) error, never a raise.
        cov = np.sum(resid**2) / (len(frames) - 2) * np.linalg.pinv(a.T @ a)
        stderr = float(np.sqrt(max(cov[0, 0], 0.0)))
    else:
        stderr = float("nan")
    return PoissonFit(float(intercept), float(slope), frames, float(r2), stderr, floor)


#: A fit on fewer frames than this has no standard error and is worth a look.
MIN_FIT_FRAMES = 3


def fit_warning(mean_y: np.ndarray, fit: PoissonFit, min_strain_fraction: float) -> str | None:
    """Why the Poisson fit is missing or rests on very few frames; None when it is sound.

    The frames fitted are those reaching ``min_strain_fraction`` of the largest ``|Sy|``,
    so one frame far above the others (a glitch, a crack opening before the break is
    seen) leaves almost nothing to fit: the warning names it.

    Parameters
    ----------
    mean_y : ndarray of shape (F,)
        Mean tensile strain Sy per frame.
    fit : PoissonFit
        The fit of :func:`fit_poisson`.
    min_strain_fraction : float
        The fraction of the largest ``|Sy|`` the fitted frames reach.

    Returns
    -------
    str or None
        One line: too few strained frames for a fit, or a fit on fewer than
        :data:`MIN_FIT_FRAMES` frames naming the frame of the largest strain.
    """
    if len(fit.frames) >= MIN_FIT_FRAMES:
        return None
    sy = np.abs(np.asarray(mean_y, float))
    largest = float(np.nanmax(sy)) if np.isfinite(sy).any() else 0.0
    if not np.isfinite(fit.intercept) and largest < fit.sy_resolved:
        return (
            f"no Poisson fit: the largest mean strain |Sy| {largest:.2g} is below the "
            f"{fit.sy_resolved:.2g} the markers' scatter resolves; the frames show no strain"
        )
    strained = int((np.isfinite(sy) & (sy > MIN_FIT_STRAIN)).sum())
    if strained < MIN_FIT_FRAMES:
        have = {0: "no frame has", 1: "only 1 frame has"}.get(
            strained, f"only {strained} frames have"
        )
        return f"{have} a mean strain Sy: the Poisson fit needs {MIN_FIT_FRAMES} or more"
    peak = int(np.nanargmax(sy))
    n = len(fit.frames)
    frames = "1 frame" if n == 1 else f"{n} frames"
    return (
        f"the Poisson fit rests on {frames}: only they reach {min_strain_fraction:g} x the "
        f"largest |Sy| ({sy[peak]:.4g}, at frame {peak}); if that frame is an outlier, "
        "check it, or lower the fit's minimum strain fraction"
    )


def jaw_slip(displacement_mm: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The y displacement (mm) of the bottom row of dots in each frame, at its middle.

    Recorded near the fixed jaw, it measures the sample sliding out of the jaw: "the
    average value of the y coordinate increase of the bottom row of dots" (end of
    section 2.3). The bottom row is the last grid row (largest image row); y grows down
    the image, so a row lifted towards a moving jaw above it reads negative. It is the
    row's displacement, so it also holds the stretch of the paper between the jaw and
    the row.

    With every marker of the row valid this is the mean of their displacements. A
    straight line is fitted to the valid markers' displacements against their column
    and taken at the mean column of the row's tracked markers, so that a marker lost
    while the row turns does not move the value (the plain mean of a 30-dot row that
    turns 0.3 deg jumps by 15 um when half of it is lost).

    Parameters
    ----------
    displacement_mm : ndarray of shape (F, R, C, 2)
        Displacements (y, x) in mm from the first frame (eq. 5,
        :func:`~.strain.displacements`); only the last grid row's y part is read.
    valid : ndarray of shape (F, R, C), bool
        Which markers are trusted; the middle is the mean column of the bottom row's
        markers valid in frame 0.

    Returns
    -------
    ndarray of shape (F,)
        The bottom row's y displacement in mm (positive: down the image; 0 in frame 0);
        NaN in a frame where no marker of the row is valid.
    """
    my = np.where(valid[:, -1], displacement_mm[:, -1, :, 0], np.nan)
    ok = np.isfinite(my)
    cols = np.arange(my.shape[1], dtype=float)
    tracked = valid[0, -1]
    middle = cols[tracked].mean() if tracked.any() else np.nan
    n = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        col_mean = np.where(ok, cols, 0.0).sum(axis=1) / n
        y_mean = np.nansum(my, axis=1) / n
        dc = np.where(ok, cols - col_mean[:, None], 0.0)
        var = (dc**2).sum(axis=1)
        cov = (dc * np.nan_to_num(my - y_mean[:, None])).sum(axis=1)
        slope = np.where(var > 0, cov / np.where(var > 0, var, 1.0), 0.0)  # one marker: flat
        return np.where(n > 0, y_mean + slope * (middle - col_mean), np.nan)


def strain_profiles(field: np.ndarray, positions_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strain profiles along the tensile direction, as in Fig. 5.

    Parameters
    ----------
    field : ndarray of shape (F, R, C)
        A local strain field (eps_y or eps_x).
    positions_mm : ndarray of shape (F, R, C, 2)
        (y, x) of every dot in mm; only the first frame's y is read, to place the rows.

    Returns
    -------
    distance_mm : ndarray of shape (R,)
        Distance of each grid row from the bottom row in the first frame.
    profile : ndarray of shape (F, R)
        Mean strain of each row (NaN for rows without a strain value).
    """
    y0 = np.nanmean(positions_mm[0, ..., 0], axis=1)
    distance = np.nanmax(y0) - y0
    counts = np.isfinite(field).sum(axis=2)
    total = np.nansum(field, axis=2)
    profile = np.where(counts > 0, total / np.maximum(counts, 1), np.nan)
    return distance, profile
