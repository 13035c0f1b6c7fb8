"""The one-line summaries of an analysis that the results box and the Track status show."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine.strain import fit_warning

if TYPE_CHECKING:
    from napari_paperstrain.engine import Analysis

__all__ = ["fit_text", "summary_text"]


def fit_text(analysis: Analysis) -> str:
    """``nu0 = 0.2495 ± 0.0003 (R² 0.449, 4 frames in the fit)``, or why there is none.

    A missing fit reads ``no Poisson fit: <reason>`` (the engine's warning), never
    ``nu0 = nan``.
    """
    fit = analysis.fit
    if np.isfinite(fit.intercept):
        stderr = f" ± {fit.intercept_stderr:.4f}" if np.isfinite(fit.intercept_stderr) else ""
        return (
            f"nu0 = {fit.intercept:.4f}{stderr} (R² {fit.r_squared:.3f}, "
            f"{len(fit.frames)} frames in the fit)"
        )
    why = fit_warning(analysis.strain.mean_y, fit, analysis.params.min_strain_fraction)
    if why is None:
        return "no Poisson fit"
    return why if why.startswith("no Poisson fit") else f"no Poisson fit: {why}"


def summary_text(analysis: Analysis) -> str:
    """The results box's line: the fit, the largest mean strain and RES."""
    sy = np.abs(analysis.strain.mean_y)
    peak = float(np.nanmax(sy)) if np.isfinite(sy).any() else float("nan")
    return (
        f"{fit_text(analysis)}; max |Sy| = {peak:.4f}; RES "
        f"{analysis.first.res_px_per_mm:.3f} px/mm"
    )
