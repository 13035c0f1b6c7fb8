"""Plots of the synchronisation (Fig. 4b) and of force against strain.

:func:`draw_sync` and :func:`draw_force` draw onto Axes they are given, so the CLI's PNGs
(:func:`write_plots`) and the napari dock (:mod:`._widgets.machine_plots`) show the same
curves from the same code.

matplotlib is optional: importing this module does not need it, :func:`write_plots` raises
ImportError without it. The PNGs are drawn on their own Agg canvas, never through pyplot,
so a Qt backend already chosen by napari is left alone.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine.io import atomic_write
from napari_paperstrain.engine.rig import RigResult
from napari_paperstrain.engine.strain import LocalCurve

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

__all__ = [
    "LOCAL_DRAWN",
    "draw_force",
    "draw_sync",
    "has_force",
    "has_stress",
    "has_sync",
    "jaw_as_crosshead",
    "write_plots",
]


#: The local strains drawn for each local curve: tensile direction first, as Sy before Sx.
LOCAL_DRAWN = ("eyy", "exx")


def has_sync(rig: RigResult) -> bool:
    """Whether there is a sync plot: the shift was found from the moving plate (also when
    not determined, which the plot shows; not when the jaw's fitted scale is nil)."""
    return rig.sync is not None and rig.jaw_mm is not None and abs(rig.sync.scale) > 1e-3


def has_force(rig: RigResult) -> bool:
    """Whether there is a force-strain plot: a machine log gave each frame a force."""
    return rig.force_n is not None


def has_stress(rig: RigResult) -> bool:
    """Whether the force can be shown as tensile stress (width and thickness known)."""
    return rig.stress_mpa is not None


def jaw_as_crosshead(rig: RigResult) -> np.ndarray:
    """The moving plate's travel (mm) as the crosshead it matched: the sync's fitted offset
    and scale undone, so that both curves of the sync plot share one axis."""
    s = rig.sync
    return (rig.jaw_mm - s.offset_mm) / s.scale


def draw_sync(top: Axes, bottom: Axes, rig: RigResult, legend_loc: str = "best") -> dict:
    """The crosshead against machine time and the jaw at image time + dt (Fig. 4b).

    Parameters
    ----------
    top, bottom : matplotlib.axes.Axes
        The curves, and the residual per frame below them (sharing the time axis).
    rig : RigResult
        With a found shift (:func:`has_sync`).
    legend_loc : str
        The legend's place; a live plot fixes it, as "best" would follow moving markers.

    Returns
    -------
    dict of str to Line2D
        ``crosshead`` (the log near the frames), ``jaw`` (per frame, shifted) and
        ``residual`` (um per frame).
    """
    s, log = rig.sync, rig.log
    t = rig.time_s + s.dt
    lo, hi = np.nanmin(t), np.nanmax(t)
    pad = 0.05 * (hi - lo) if hi > lo else 1.0
    near = (log.time_s >= lo - pad) & (log.time_s <= hi + pad)
    (cross,) = top.plot(log.time_s[near], log.crosshead_mm[near], "-",
                        color="0.35", lw=1.0, label="machine crosshead")  # fmt: skip
    (jaw,) = top.plot(t, jaw_as_crosshead(rig), "o", ms=3.5, color="C1",
                      label="moving plate (images), shifted")  # fmt: skip
    top.set_ylabel("crosshead (mm)")
    top.set_title(
        f"dt = {s.dt:+.3f} s +- {s.dt_uncertainty:.3f} s, residual "
        f"{s.residual_rms_mm * 1000:.3g} um over {s.n_used} frames"
    )
    top.legend(loc=legend_loc, fontsize=8)
    bottom.axhline(0.0, color="0.6", lw=0.8)
    (residual,) = bottom.plot(t, s.residual_mm * 1000, ".", color="C1")
    bottom.set_ylabel("residual (um)")
    bottom.set_xlabel("machine time (s)")
    return {"crosshead": cross, "jaw": jaw, "residual": residual}


def draw_force(
    ax: Axes,
    rig: RigResult,
    stress: bool = False,
    legend_loc: str = "best",
    local: Sequence[LocalCurve] = (),
) -> dict[str, Line2D]:
    """Force (or tensile stress) at each frame against its mean and local optical strains.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    rig : RigResult
        With a machine log (:func:`has_force`).
    stress : bool
        Tensile stress (MPa) instead of force; needs :func:`has_stress`.
    legend_loc : str
        As in :func:`draw_sync`.
    local : sequence of LocalCurve
        Nodes whose local ``eyy`` (solid) and ``exx`` (dashed) are drawn too, one colour
        each (:func:`~.engine.strain.local_curves` of ``rig.analysis``).

    Returns
    -------
    dict of str to Line2D
        ``sy`` and ``sx`` (x in %, one point per frame), ``break`` when the tensile
        properties were computed, and ``local{i}_eyy``, ``local{i}_exx`` for ``local[i]``.
    """
    a = rig.analysis
    y = rig.stress_mpa if stress else rig.force_n
    lines = {}
    (lines["sy"],) = ax.plot(100 * a.strain.mean_y, y, "o-", ms=3, label="Sy (tensile direction)")
    (lines["sx"],) = ax.plot(100 * a.strain.mean_x, y, "s-", ms=3, label="Sx (across)")
    for i, curve in enumerate(local):
        for key, style in zip(LOCAL_DRAWN, ("^-", "v--"), strict=True):
            (lines[f"local{i}_{key}"],) = ax.plot(
                100 * curve.strains[key], y, style, ms=3, lw=1.0, color=f"C{i + 2}",
                label=f"{key} {curve.label}",
            )  # fmt: skip
    if rig.tensile is not None:
        # The break is a sample of the log, between frames: its own strain and force.
        p = rig.tensile
        at = p.break_force_n / (rig.width_mm * rig.thickness_mm) if stress else p.break_force_n
        (lines["break"],) = ax.plot(p.stretch_at_break_pct, at, "kx", ms=8, label="break")
    ax.set_xlabel("optical strain, mean and local (%)" if local else "mean optical strain (%)")
    ax.set_ylabel("tensile stress (MPa)" if stress else "force (N)")
    ax.legend(loc=legend_loc, fontsize=8)
    return lines


def _figure(rows: int) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 2.6 * rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _sync_figure(rig: RigResult) -> Figure:
    fig = _figure(2)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    draw_sync(top, bottom, rig)
    return fig


def _force_figure(rig: RigResult, local: Sequence[LocalCurve]) -> Figure:
    fig = _figure(1)
    draw_force(fig.subplots(), rig, local=local)
    return fig


def write_plots(
    rig: RigResult, out_dir: str | Path, local: Sequence[LocalCurve] = ()
) -> list[Path]:
    """Write ``sync.png`` (when the shift was found) and ``force_strain.png`` (with a log).

    Parameters
    ----------
    rig : RigResult
    out_dir : str or Path
    local : sequence of LocalCurve
        Local strain curves drawn in ``force_strain.png`` with the mean strains.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ImportError
        matplotlib is not installed.
    """
    out, written = Path(out_dir), []
    figures = []
    if has_sync(rig):
        figures.append(("sync.png", _sync_figure(rig)))
    if has_force(rig):
        figures.append(("force_strain.png", _force_figure(rig, local)))
    for name, fig in figures:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        atomic_write(out / name, buf.getvalue())  # never a half-written plot
        written.append(out / name)
    return written
