"""Self-contained HTML reports of an analysis and of a test programme, from result files.

:func:`write_analysis_report` reads a results folder alone (``strain.csv``,
``summary.json``, ``fields.npz`` and, where present, ``sync.json`` and ``tensile.json``)
and writes one HTML file with its figures embedded as base64 PNG: force against strain
(with a machine log), Poisson's ratio against strain with the linear fit (the paper's
Fig. 6), strain profiles at chosen strain levels (Fig. 5), strain maps at those levels,
the synchronisation (Fig. 4b, where the shift was found from the moving plate) and the
heterogeneity of the local strains per frame. :func:`write_programme_report` adds the
specimens' table, the statistics per direction and MD against CD overlaid.

The figures are drawn on their own Agg canvas, never through pyplot (a Qt backend chosen by
napari is left alone); importing this module needs no matplotlib, drawing does.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine.io import atomic_write
from napari_paperstrain.workflow._programme import (
    PROPERTIES,
    poisson_name,
    read_strain_csv,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "DEFAULT_LEVELS",
    "REPORT_FILE",
    "ResultsData",
    "analysis_report",
    "heterogeneity",
    "level_frames",
    "programme_report",
    "read_results",
    "write_analysis_report",
    "write_programme_report",
]

#: The analysis report's file in a results folder.
REPORT_FILE = "report.html"
#: Strain levels of the profiles and maps: fractions of the largest mean strain.
DEFAULT_LEVELS = (0.25, 0.5, 0.75, 1.0)
_PERCENTILES = (5, 25, 50, 75, 95)
_COLOURS = {"MD": "tab:blue", "CD": "tab:orange"}


@dataclass(frozen=True)
class ResultsData:
    """What a results folder holds, read once (None for a file that is not there)."""

    folder: Path
    strain: dict[str, np.ndarray]
    summary: dict
    fields: dict[str, np.ndarray] | None
    sync: dict | None
    tensile: dict | None


def _json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def read_results(folder: str | Path) -> ResultsData:
    """Read a results folder's files for a report.

    Raises
    ------
    ValueError
        No ``strain.csv`` or ``summary.json`` in ``folder``.
    """
    folder = Path(folder)
    if not (folder / "strain.csv").is_file() or not (folder / "summary.json").is_file():
        raise ValueError(
            f"{folder} holds no strain.csv and summary.json; give a results folder "
            "(written by paperstrain analyze, run or batch)"
        )
    fields = None
    if (folder / "fields.npz").is_file():
        with np.load(folder / "fields.npz") as z:
            fields = {k: z[k] for k in z.files}
    return ResultsData(
        folder,
        read_strain_csv(folder / "strain.csv"),
        _json(folder / "summary.json"),
        fields,
        _json(folder / "sync.json"),
        _json(folder / "tensile.json"),
    )


def level_frames(mean_strain: np.ndarray, levels: Sequence[float] = DEFAULT_LEVELS) -> list[int]:
    """The frames whose mean strain is nearest each level (a fraction of the largest |strain|).

    Parameters
    ----------
    mean_strain : ndarray (F,)
        The mean strain in the tensile direction per frame (NaN where not measured).
    levels : sequence of float
        Fractions in (0, 1] of the largest absolute mean strain.

    Returns
    -------
    list of int
        One frame per level, repeated frames dropped, in the levels' order.
    """
    e = np.abs(np.asarray(mean_strain, dtype=np.float64))
    if not np.isfinite(e).any():
        return []
    top = np.nanmax(e)
    frames: list[int] = []
    for level in levels:
        f = int(np.nanargmin(np.abs(e - level * top)))
        if f not in frames:
            frames.append(f)
    return frames


def heterogeneity(eps: np.ndarray, valid: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Spread of the local strains per frame: mean, SD, CoV and percentiles.

    Parameters
    ----------
    eps : ndarray (F, R, C)
        A local strain field (e.g. ``eps_y`` of fields.npz), NaN where not measured.
    valid : ndarray (F, R, C) of bool, optional
        Nodes to use (default: the finite ones).

    Returns
    -------
    dict
        Arrays (F,): ``n``, ``mean``, ``sd`` (n - 1), ``cov_pct`` (100 SD / |mean|, NaN
        for a zero mean) and ``p5``, ``p25``, ``p50``, ``p75``, ``p95``.
    """
    eps = np.asarray(eps, dtype=np.float64)
    ok = np.isfinite(eps) if valid is None else np.asarray(valid, bool) & np.isfinite(eps)
    out = {k: np.full(len(eps), np.nan) for k in ("n", "mean", "sd", "cov_pct")}
    out |= {f"p{q}": np.full(len(eps), np.nan) for q in _PERCENTILES}
    for f in range(len(eps)):
        x = eps[f][ok[f]]
        out["n"][f] = len(x)
        if not len(x):
            continue
        out["mean"][f] = x.mean()
        out["sd"][f] = x.std(ddof=1) if len(x) > 1 else np.nan
        if out["mean"][f] != 0:
            out["cov_pct"][f] = 100.0 * out["sd"][f] / abs(out["mean"][f])
        for q, v in zip(_PERCENTILES, np.percentile(x, _PERCENTILES), strict=True):
            out[f"p{q}"][f] = v
    return out


# -- drawing ---------------------------------------------------------------------------------


def _figure(width: float = 6.4, height: float = 4.0) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _has(data: dict[str, np.ndarray], *names: str) -> bool:
    return all(n in data and np.isfinite(data[n]).any() for n in names)


def _force_figure(r: ResultsData) -> Figure:
    s = r.strain
    fig = _figure()
    ax = fig.add_subplot()
    ax.plot(100 * s["mean_strain_y"], s["force_n"], ".-", color="k", label="force")
    t = r.tensile or {}
    # tensile.json's indices count the log's samples ("samples" present), not the frames:
    # the break is drawn from its strain and force, the stiffness window only on frames.
    on_log = "samples" in t
    if t.get("break_force_n") is not None and t.get("stretch_at_break_pct") is not None:
        brk = (t["stretch_at_break_pct"], t["break_force_n"])
    elif t.get("break_index") is not None and not on_log:
        b = t["break_index"]
        brk = (100 * s["mean_strain_y"][b], s["force_n"][b])
    else:
        brk = None
    if brk is not None:
        ax.plot(
            *brk,
            "o",
            color="tab:red",
            label=f"break: {t.get('tensile_strength_kn_m', math.nan):.4g} kN/m",
        )
    window = None if on_log else t.get("stiffness_window")
    if window and t.get("tensile_stiffness_kn_m") is not None and t.get("width_mm"):
        i, j = window
        e = s["mean_strain_y"][i : j + 1]
        # The stiffness line through the window's centroid, slope S_b * b (N per strain).
        slope = t["tensile_stiffness_kn_m"] * t["width_mm"]
        e0, f0 = np.nanmean(e), np.nanmean(s["force_n"][i : j + 1])
        ax.plot(
            100 * e,
            f0 + slope * (e - e0),
            "--",
            color="tab:blue",
            label=f"stiffness {t['tensile_stiffness_kn_m']:.4g} kN/m",
        )
    ax.set(xlabel="mean strain Sy (%)", ylabel="force (N)", title="Force against strain")
    ax.legend(loc="best")
    return fig


def _poisson_figure(r: ResultsData) -> Figure:
    s = r.strain
    fit = r.summary.get("poisson_fit") or {}
    fig = _figure()
    ax = fig.add_subplot()
    x, nu = 100 * s["mean_strain_y"], s["poisson"]
    used = s["used_in_fit"] == 1
    ax.plot(x[~used], nu[~used], "o", color="0.6", mfc="none", label="frames not fitted")
    ax.plot(x[used], nu[used], "o", color="k", label="frames fitted")
    if fit.get("nu0") is not None and fit.get("slope") is not None:
        top = np.nanmax(np.abs(s["mean_strain_y"]))
        e = np.linspace(0.0, top if np.isfinite(top) else 0.0, 50)
        r2 = fit.get("r_squared")
        ax.plot(
            100 * e,
            fit["nu0"] + fit["slope"] * e,
            "-",
            color="tab:red",
            label=f"nu = {fit['nu0']:.4f} + {fit['slope']:.4g} Sy"
            + (f" (R^2 {r2:.3f})" if r2 is not None else ""),
        )
    finite = nu[used][np.isfinite(nu[used])]
    if len(finite):  # frames near zero strain give wild ratios: frame the fitted ones
        lo, hi = finite.min(), finite.max()
        pad = max(0.05, hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
    ax.set(xlabel="mean strain Sy (%)", ylabel="Poisson's ratio", title="Poisson's ratio (Fig. 6)")
    ax.legend(loc="best")
    return fig


def _profiles_figure(r: ResultsData, frames: list[int]) -> Figure:
    z = r.fields
    fig = _figure(8.0, 3.6)
    axes = fig.subplots(1, 2)
    d = z["profile_distance_mm"]
    for f in frames:
        label = f"frame {f}: Sy {100 * r.strain['mean_strain_y'][f]:.3g} %"
        axes[0].plot(d, 100 * z["profile_y"][f], ".-", label=label)
        axes[1].plot(d, 100 * z["profile_x"][f], ".-", label=label)
    axes[0].set(xlabel="distance (mm)", ylabel="strain (%)", title="Profile of Sy")
    axes[1].set(xlabel="distance (mm)", ylabel="strain (%)", title="Profile of Sx")
    axes[0].legend(loc="best", fontsize="small")
    return fig


def _maps_figure(r: ResultsData, frames: list[int]) -> Figure:
    z = r.fields
    fig = _figure(2.2 * len(frames) + 1.2, 5.0)
    axes = np.atleast_2d(fig.subplots(2, len(frames), squeeze=False))
    for row, name in enumerate(("eps_y", "eps_x")):
        field = 100 * np.where(z["valid"], z[name], np.nan)
        chosen = field[frames]
        finite = chosen[np.isfinite(chosen)]
        lo, hi = (finite.min(), finite.max()) if len(finite) else (0.0, 1.0)
        image = None
        for k, f in enumerate(frames):
            ax = axes[row, k]
            image = ax.imshow(field[f], vmin=lo, vmax=hi, cmap="viridis", interpolation="nearest")
            ax.set_title(f"{name} frame {f}", fontsize="small")
            ax.set_xticks([])
            ax.set_yticks([])
        fig.colorbar(image, ax=axes[row].tolist(), label=f"{name} (%)", shrink=0.9)
    return fig


def _sync_figure(r: ResultsData) -> Figure:
    s, info = r.strain, r.sync
    t = s["machine_time_s"]
    jaw = (s["jaw_mm"] - info["offset_mm"]) / info["scale"]
    fig = _figure(6.4, 4.6)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    top.plot(t, s["crosshead_mm"], "-", color="k", label="crosshead (machine log)")
    top.plot(
        t,
        jaw,
        "o",
        color="tab:red",
        mfc="none",
        label=f"moving plate at image time + dt ({info['dt_s']:+.3f} s)",
    )
    top.set(ylabel="travel (mm)", title="Synchronisation (Fig. 4b)")
    top.legend(loc="best")
    bottom.plot(t, 1000 * (jaw - s["crosshead_mm"]), ".-", color="tab:red")
    bottom.axhline(0.0, color="0.5", lw=0.8)
    bottom.set(xlabel="machine time (s)", ylabel="residual (um)")
    return fig


def _heterogeneity_figure(r: ResultsData) -> Figure:
    z = r.fields
    fig = _figure(8.0, 3.6)
    axes = fig.subplots(1, 2)
    x = 100 * r.strain["mean_strain_y"]
    for ax, name in zip(axes, ("eps_y", "eps_x"), strict=True):
        h = heterogeneity(z[name], z["valid"])
        ax.fill_between(
            x,
            100 * h["p5"],
            100 * h["p95"],
            color="tab:blue",
            alpha=0.2,
            label="5-95th percentile",
        )
        ax.fill_between(
            x,
            100 * h["p25"],
            100 * h["p75"],
            color="tab:blue",
            alpha=0.4,
            label="25-75th percentile",
        )
        ax.plot(x, 100 * h["p50"], "-", color="tab:blue", label="median")
        ax.plot(x, 100 * h["sd"], "--", color="k", label="SD")
        ax.set(xlabel="mean strain Sy (%)", ylabel=f"local {name} (%)", title=f"Spread of {name}")
    axes[0].legend(loc="best", fontsize="small")
    return fig


# -- HTML ------------------------------------------------------------------------------------

_STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 70em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: right; }
th { background: #eee; } td.text { text-align: left; }
figure { margin: 1em 0 2em; } figcaption { font-size: 0.9em; color: #444; }
img { max-width: 100%; } .note { color: #a40; } .wide { overflow-x: auto; }
"""


def _img(fig: Figure, alt: str, caption: str) -> str:
    data = base64.b64encode(_png(fig)).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, float | np.floating):
        return f"{value:.{digits}g}"
    return html.escape(str(value))


def _table(head: Sequence[str], rows: Sequence[Sequence], text_cols: int = 0) -> str:
    # In a scrolling box: the specimens' table is wider than a page.
    out = ['<div class="wide"><table><tr>', *(f"<th>{html.escape(h)}</th>" for h in head)]
    out.append("</tr>")
    for row in rows:
        cells = (
            f'<td class="text">{_fmt(v)}</td>' if i < text_cols else f"<td>{_fmt(v)}</td>"
            for i, v in enumerate(row)
        )
        out += ["<tr>", *cells, "</tr>"]
    return "".join(out) + "</table></div>"


# Once the page is loaded, the number of figures the browser decoded is set on <body>
# (data-figures-decoded): a headless browser's --dump-dom shows it (scripts/report_screenshot.py).
_COUNT_DECODED = (
    "<script>addEventListener('load', () => { document.body.dataset.figuresDecoded = "
    "[...document.images].filter(i => i.complete && i.naturalWidth > 0).length; });</script>"
)


def _page(title: str, body: Sequence[str]) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style>{_COUNT_DECODED}</head><body>"
        f"<h1>{html.escape(title)}</h1>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def _key_numbers(r: ResultsData) -> str:
    s, fit = r.summary, r.summary.get("poisson_fit") or {}
    rows = [
        ("frames", s.get("frames")),
        ("markers found (first frame)", s.get("markers_found")),
        ("markers valid (last frame)", s.get("markers_valid_last_frame")),
        ("largest mean strain Sy (%)", 100 * (s.get("max_mean_strain_y") or math.nan)),
        ("nu at zero strain (fit intercept)", fit.get("nu0")),
        ("nu fit slope (per unit strain)", fit.get("slope")),
        ("nu fit R^2", fit.get("r_squared")),
        ("frames fitted", len(fit.get("frames") or [])),
        ("break frame", s.get("break_frame")),
    ]
    t = r.tensile or {}
    for key in (
        "tensile_strength_kn_m",
        "stretch_at_break_pct",
        "tea_j_m2",
        "tensile_stiffness_kn_m",
        "width_mm",
    ):
        if t.get(key) is not None:
            rows.append((key, t[key]))
    return _table(("quantity", "value"), rows, text_cols=1)


def _heterogeneity_table(r: ResultsData) -> str:
    z = r.fields
    h = heterogeneity(z["eps_y"], z["valid"])
    e = r.strain["mean_strain_y"]
    rows = [
        (
            f,
            100 * e[f],
            int(h["n"][f]),
            100 * h["mean"][f],
            100 * h["sd"][f],
            h["cov_pct"][f],
            *(100 * h[f"p{q}"][f] for q in _PERCENTILES),
        )
        for f in range(len(e))
    ]
    head = (
        "frame",
        "mean Sy (%)",
        "nodes",
        "local mean (%)",
        "SD (%)",
        "CoV (%)",
        *(f"p{q} (%)" for q in _PERCENTILES),
    )
    return _table(head, rows)


def _analysis_body(r: ResultsData, levels: Sequence[float]) -> list[str]:
    body = [f"<p>Results folder: <code>{html.escape(str(r.folder))}</code></p>", _key_numbers(r)]
    if _has(r.strain, "force_n"):
        body.append(
            _img(
                _force_figure(r),
                "force-strain",
                "Machine force against the optical "
                "mean strain Sy; the break and the tensile stiffness's window marked.",
            )
        )
    else:
        why = (r.tensile or {}).get("error") or "no machine log: the project has no force"
        body.append(f'<p class="note">No force-strain plot: {html.escape(why)}.</p>')
    body.append(
        _img(
            _poisson_figure(r),
            "poisson",
            "Poisson's ratio against the mean strain, "
            "with the linear fit over the fitted frames (intercept: nu at zero strain).",
        )
    )
    frames = level_frames(r.strain["mean_strain_y"], levels)
    if r.fields is not None and frames:
        body.append(
            _img(
                _profiles_figure(r, frames),
                "profiles",
                f"Strain profiles along the sample at {len(frames)} strain levels (Fig. 5).",
            )
        )
        body.append(
            _img(
                _maps_figure(r, frames),
                "maps",
                "Local strain maps (grid rows down, "
                "columns across) at the same levels; one colour scale per component.",
            )
        )
    if r.sync and r.sync.get("found") and _has(r.strain, "jaw_mm", "crosshead_mm"):
        body.append(
            _img(
                _sync_figure(r),
                "sync",
                "The crosshead from the machine log and the "
                "moving plate's travel shifted by dt; residual below.",
            )
        )
    if r.fields is not None:
        body.append(
            _img(
                _heterogeneity_figure(r),
                "heterogeneity",
                "Heterogeneity of the local "
                "strains per frame: percentiles and SD across the grid.",
            )
        )
        body += ["<h2>Heterogeneity of local Sy per frame</h2>", _heterogeneity_table(r)]
    return body


def analysis_report(
    results: str | Path | ResultsData,
    *,
    levels: Sequence[float] = DEFAULT_LEVELS,
    title: str | None = None,
) -> str:
    """One analysis's report as a self-contained HTML page (module docstring).

    Parameters
    ----------
    results : str, Path or ResultsData
        A results folder, or what :func:`read_results` read from one.
    levels : sequence of float
        Strain levels of the profiles and maps (fractions of the largest mean strain).
    title : str, optional
        Default: the results folder's name.

    Returns
    -------
    str
        The HTML.
    """
    r = results if isinstance(results, ResultsData) else read_results(results)
    return _page(title or f"paperstrain analysis: {r.folder.name}", _analysis_body(r, levels))


def write_analysis_report(
    results: str | Path, out: str | Path | None = None, *, levels: Sequence[float] = DEFAULT_LEVELS
) -> Path:
    """Write :func:`analysis_report` to ``out`` (default: ``report.html`` in ``results``)."""
    path = Path(out) if out is not None else Path(results) / REPORT_FILE
    atomic_write(path, analysis_report(results, levels=levels).encode())
    return path


# -- programme -------------------------------------------------------------------------------


def _overlay_figure(data: dict[str, tuple[str, ResultsData]], force: bool) -> Figure:
    fig = _figure()
    ax = fig.add_subplot()
    seen: set[str] = set()
    for name, (direction, r) in data.items():
        s = r.strain
        x = 100 * s["mean_strain_y"]
        label = direction if direction not in seen else None
        seen.add(direction)
        colour = _COLOURS[direction]
        if force:
            b = (r.tensile or {}).get("width_mm")
            ax.plot(x, s["force_n"] / b, "-", color=colour, label=label)
            peak = int(np.nanargmax(s["force_n"]))
            ax.annotate(name, (x[peak], s["force_n"][peak] / b), fontsize="x-small", color=colour)
        else:
            used = s["used_in_fit"] == 1
            ax.plot(x[used], s["poisson"][used], "o", color=colour, ms=4, label=label)
            fit = r.summary.get("poisson_fit") or {}
            if fit.get("nu0") is not None and fit.get("slope") is not None:
                e = np.linspace(0.0, np.nanmax(np.abs(s["mean_strain_y"])), 20)
                ax.plot(100 * e, fit["nu0"] + fit["slope"] * e, "-", color=colour, lw=0.8)
    if force:
        ax.set(
            xlabel="mean strain Sy (%)",
            ylabel="force per width (kN/m)",
            title="Force per width against strain: MD and CD",
        )
    else:
        ax.set(
            xlabel="mean strain Sy (%)",
            ylabel="Poisson's ratio",
            title="Poisson's ratio against strain: nu_MD-CD and nu_CD-MD",
        )
    ax.legend(loc="best")
    return fig


def _property_figure(rows: Sequence[dict], summary: Sequence[dict]) -> Figure:
    keys = [p for p in PROPERTIES if any(r.get(p.key) is not None for r in rows)]
    n_cols = 4
    n_rows = max(1, math.ceil(len(keys) / n_cols))
    fig = _figure(10.0, 2.4 * n_rows)
    axes = np.atleast_1d(fig.subplots(n_rows, n_cols, squeeze=False).ravel())
    stats = {(s["direction"], s["property"].split("_MD-")[0].split("_CD-")[0]): s for s in summary}
    for ax, p in zip(axes, keys, strict=False):
        for k, direction in enumerate(("MD", "CD")):
            values = [
                r[p.key] for r in rows if r["direction"] == direction and r.get(p.key) is not None
            ]
            ax.plot(np.full(len(values), k), values, "o", color=_COLOURS[direction], mfc="none")
            s = stats.get((direction, p.key))
            if s and s["mean"] is not None:
                lo, hi = s["ci95_low"], s["ci95_high"]
                err = None if lo is None else [[s["mean"] - lo], [hi - s["mean"]]]
                ax.errorbar([k + 0.2], [s["mean"]], yerr=err, fmt="s", color="k", capsize=3)
        ax.set_xticks([0, 1], ["MD", "CD"])
        ax.set_xlim(-0.5, 1.5)
        ax.set_title(f"{p.label}" + (f" ({p.unit})" if p.unit else ""), fontsize="small")
    for ax in axes[len(keys) :]:
        ax.set_visible(False)
    return fig


def _specimen_table(rows: Sequence[dict]) -> str:
    text = ("specimen", "direction", "status", "conditioning")
    numbers = ("grammage_g_m2", "width_mm", *(p.key for p in PROPERTIES))
    body = [(*(r.get(k) for k in text), *(r.get(k) for k in numbers)) for r in rows]
    return _table((*text, *numbers), body, text_cols=len(text))


def _summary_table(summary: Sequence[dict]) -> str:
    head = (
        "direction",
        "property",
        "unit",
        "n",
        "mean",
        "SD",
        "CoV (%)",
        "95 % CI low",
        "95 % CI high",
    )
    body = [
        (
            s["direction"],
            s["property"],
            s["unit"],
            s["n"],
            s["mean"],
            s["sd"],
            s["cov_pct"],
            s["ci95_low"],
            s["ci95_high"],
        )
        for s in summary
    ]
    return _table(head, body, text_cols=3)


def programme_report(
    rows: Sequence[dict], summary: Sequence[dict], *, title: str = "paperstrain programme"
) -> str:
    """A programme's report as a self-contained HTML page.

    Parameters
    ----------
    rows : sequence of dict
        The specimens' rows (``programme_specimens.csv``'s columns; ``results`` is each
        specimen's results folder, read for the overlaid curves).
    summary : sequence of dict
        The statistics per direction (:func:`~._programme.direction_statistics`).
    title : str
        The page's heading.

    Returns
    -------
    str
        The HTML.
    """
    data = {}
    for r in rows:
        if r["status"].startswith("ok"):
            data[r["specimen"]] = (r["direction"], read_results(r["results"]))
    body = [
        "<p>Mean, sample SD (n - 1), CoV and the 95 % confidence interval of the mean "
        "(Student's t) per direction, per PN-EN ISO 1924-2 / TAPPI T494. Poisson's ratios "
        "are named after the direction stretched: nu_MD-CD for MD specimens, nu_CD-MD for "
        "CD specimens.</p>",
        "<h2>Statistics per direction</h2>",
        _summary_table(summary),
        "<h2>Specimens</h2>",
        _specimen_table(rows),
    ]
    notes = [f"{r['specimen']}: {r['force_note']}" for r in rows if r.get("force_note")]
    notes += [f"{r['specimen']}: {r['status']}" for r in rows if not r["status"].startswith("ok")]
    if notes:
        body.append("<h2>Notes</h2><ul>")
        body += [f'<li class="note">{html.escape(n)}</li>' for n in notes]
        body.append("</ul>")
    with_force = {
        k: v
        for k, v in data.items()
        if _has(v[1].strain, "force_n") and (v[1].tensile or {}).get("width_mm")
    }
    if with_force:
        body.append(
            _img(
                _overlay_figure(with_force, True),
                "force-strain MD CD",
                "Force per width against strain, MD and CD overlaid.",
            )
        )
    if data:
        body.append(
            _img(
                _overlay_figure(data, False),
                "poisson MD CD",
                "Poisson's ratio against strain over the fitted frames, with each "
                "specimen's linear fit; MD and CD overlaid.",
            )
        )
        body.append(
            _img(
                _property_figure(rows, summary),
                "properties",
                "Each specimen's value (circles) and the direction's mean with its "
                "95 % confidence interval (squares).",
            )
        )
    names = ", ".join(sorted({poisson_name(r["direction"]) for r in rows}))
    body.append(f"<p>Poisson's ratios in this programme: {html.escape(names)}.</p>")
    return _page(title, body)


def write_programme_report(
    out: str | Path, rows: Sequence[dict], summary: Sequence[dict], *, title: str | None = None
) -> Path:
    """Write :func:`programme_report` to the file ``out``."""
    path = Path(out)
    text = programme_report(rows, summary, title=title or "paperstrain programme")
    atomic_write(path, text.encode())
    return path
