"""PNG plots of the synchronisation (Fig. 4b) and of force against strain.

matplotlib is optional: importing this module does not need it, :func:`write_plots` raises
ImportError without it. Figures are drawn on their own Agg canvas, never through pyplot,
so a Qt backend already chosen by napari is left alone.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .engine.results import atomic_write
from .engine.rig import RigResult

__all__ = ["write_plots"]


def _figure(rows: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 2.6 * rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _sync_figure(rig: RigResult):
    s, log = rig.sync, rig.log
    fig = _figure(2)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    t = rig.time_s + s.dt
    lo, hi = np.nanmin(t), np.nanmax(t)
    pad = 0.05 * (hi - lo) if hi > lo else 1.0
    near = (log.time_s >= lo - pad) & (log.time_s <= hi + pad)
    top.plot(log.time_s[near], log.crosshead_mm[near], "-",
             color="0.35", lw=1.0, label="machine crosshead")  # fmt: skip
    # The jaw as the crosshead it matched: its fitted offset and scale undone.
    top.plot(t, (rig.jaw_mm - s.offset_mm) / s.scale, "o", ms=3.5, color="C1",
             label="moving plate (images), shifted")  # fmt: skip
    top.set_ylabel("crosshead (mm)")
    top.set_title(
        f"dt = {s.dt:+.3f} s +- {s.dt_uncertainty:.3f} s, residual "
        f"{s.residual_rms_mm * 1000:.3g} um over {s.n_used} frames"
    )
    top.legend(loc="best", fontsize=8)
    bottom.axhline(0.0, color="0.6", lw=0.8)
    bottom.plot(t, s.residual_mm * 1000, ".", color="C1")
    bottom.set_ylabel("residual (um)")
    bottom.set_xlabel("machine time (s)")
    return fig


def _force_figure(rig: RigResult):
    a = rig.analysis
    fig = _figure(1)
    ax = fig.subplots()
    ax.plot(100 * a.strain.mean_y, rig.force_n, "o-", ms=3, label="Sy (tensile direction)")
    ax.plot(100 * a.strain.mean_x, rig.force_n, "s-", ms=3, label="Sx (across)")
    if rig.tensile is not None:
        b = rig.tensile.break_index
        ax.plot(100 * a.strain.mean_y[b], rig.force_n[b], "kx", ms=8, label="break")
    ax.set_xlabel("mean optical strain (%)")
    ax.set_ylabel("force (N)")
    ax.legend(loc="best", fontsize=8)
    return fig


def write_plots(rig: RigResult, out_dir: str | Path) -> list[Path]:
    """Write ``sync.png`` (when the shift was found) and ``force_strain.png`` (with a log).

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
    if rig.sync is not None and rig.jaw_mm is not None:
        figures.append(("sync.png", _sync_figure(rig)))
    if rig.force_n is not None:
        figures.append(("force_strain.png", _force_figure(rig)))
    for name, fig in figures:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        atomic_write(out / name, buf.getvalue())  # never a half-written plot
        written.append(out / name)
    return written
