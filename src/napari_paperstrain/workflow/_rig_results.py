"""The plate and machine result files: columns added to ``strain.csv``, ``plates.npz``,
``sync.json``, ``tensile.json``, ``local_strain_force.csv`` and the plots (listed in
:mod:`._rig_options`).

Written by ``paperstrain analyze``, ``paperstrain run`` and napari's "Save project" alike.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import LocalStrainError
from napari_paperstrain.engine.io import atomic_write
from napari_paperstrain.engine.rig import RigResult, camera_drift
from napari_paperstrain.engine.strain import (
    COMPONENTS,
    DEFAULT_NODES,
    LocalCurve,
    NodeChoice,
    local_curves,
)

__all__ = ["LOCAL_COLUMNS", "MACHINE_FILES", "write_machine_results"]

#: Every file :func:`write_machine_results` may add beside the standard results.
MACHINE_FILES = (
    "plates.npz",
    "sync.json",
    "tensile.json",
    "sync.png",
    "force_strain.png",
    "local_strain_force.csv",
)
#: ``local_strain_force.csv``: one row per local curve per frame, curve by curve.
LOCAL_COLUMNS = (
    "frame",
    "time_s",
    "force_n",
    "stress_mpa",
    "curve",
    "node_row",
    "node_col",
    "last_row",
    "last_col",
    "valid_nodes",
    *COMPONENTS,
)


def _fmt(value: float) -> str:
    return repr(float(value)) if np.isfinite(value) else ""


def _extra_columns(rig: RigResult) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {}
    if rig.camera is not None:
        drift = camera_drift(rig.camera, np.nanmean(rig.analysis.first.corners, axis=0))
        cols |= {"camera_dy_px": drift[:, 0], "camera_dx_px": drift[:, 1]}
        cols["camera_rotation_deg"] = drift[:, 2]
    if rig.jaw_mm is not None:
        cols["jaw_mm"] = rig.jaw_mm
    if rig.time_s is not None:
        cols["time_s"] = rig.time_s
    if rig.force_n is not None:
        cols["machine_time_s"] = rig.time_s + rig.dt_s
        cols |= {"force_n": rig.force_n, "crosshead_mm": rig.crosshead_mm}
        nan = np.full(len(rig.force_n), np.nan)
        cols["stress_mpa"] = rig.stress_mpa if rig.stress_mpa is not None else nan
    return cols


def _append_columns(path: Path, cols: dict[str, np.ndarray]) -> None:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(rows[0] + list(cols))
    for i, row in enumerate(rows[1:]):
        writer.writerow(row + [_fmt(v[i]) for v in cols.values()])
    atomic_write(path, buf.getvalue().encode())


def _local_csv(rig: RigResult, curves: Sequence[LocalCurve]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(LOCAL_COLUMNS)
    nan = np.full(len(rig.force_n), np.nan)
    stress = rig.stress_mpa if rig.stress_mpa is not None else nan
    for c in curves:
        for f in range(len(rig.force_n)):
            head = (f, _fmt(rig.time_s[f]), _fmt(rig.force_n[f]), _fmt(stress[f]), c.kind)
            nodes = (*c.first, *c.last, int(c.valid_nodes[f]))
            writer.writerow(head + nodes + tuple(_fmt(c.strains[k][f]) for k in COMPONENTS))
    return buf.getvalue().encode()


def _json(value):
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, tuple | list):
        return [_json(v) for v in value]
    return value


def _sync_json(rig: RigResult) -> dict:
    s = rig.sync
    found = s is not None and s.determined
    info = {"dt_s": rig.dt_s, "found": found, "time_source": rig.time_source}
    if s is not None:
        info |= {
            "determined": s.determined,
            "problem": s.problem,
            "dt_uncertainty_s": s.dt_uncertainty,
            "residual_rms_mm": s.residual_rms_mm,
            "frames_used": s.n_used,
            "offset_mm": s.offset_mm,
            "scale": s.scale,
        }
    t = rig.time_s
    info["frame_interval_s"] = float(np.median(np.diff(t))) if len(t) > 1 else None
    info["machine_log"] = str(rig.log.source) if rig.log.source else None
    info["log_columns"] = dict(rig.log.columns)
    return {k: _json(v) for k, v in info.items()}


def _shift_summary(rig: RigResult) -> dict:
    """summary.json's ``time_shift``: the shift, whence, and whether forces were taken."""
    s = rig.sync
    info = {
        "dt_s": rig.dt_s,
        "source": "given" if s is None else "moving plate",
        "determined": s is None or s.determined,
        "problem": None if s is None else s.problem,
        "forces_written": rig.force_n is not None,
    }
    return {k: _json(v) for k, v in info.items()}


def _add_to_summary(out: Path, entries: dict) -> None:
    """Merge ``entries`` into ``out/summary.json`` (written by the standard results)."""
    path = out / "summary.json"
    data = json.loads(path.read_text()) | entries
    atomic_write(path, json.dumps(data, indent=2).encode())


def _tensile_json(rig: RigResult) -> dict:
    values = asdict(rig.tensile) if rig.tensile is not None else {}
    spec = {
        "width_mm": rig.width_mm,
        "thickness_mm": rig.thickness_mm,
        "clamp_length_mm": rig.clamp_length_mm,
        "strain": "mean_strain_y (optical)",
        "standard": "PN-EN ISO 1924-2",
        "error": rig.tensile_error,
    }
    return {k: _json(v) for k, v in (values | spec).items()}


def write_machine_results(
    rig: RigResult | None,
    out_dir,
    quiet: bool = False,
    command: str = "analyze",
    local_nodes: Sequence[NodeChoice] | None = None,
) -> list[Path]:
    """Add the plate and machine columns and files to the results in ``out_dir``.

    Parameters
    ----------
    rig : RigResult or None
        None: nothing to add.
    out_dir : path-like
        Holding the standard result files already.
    quiet : bool
        No summary lines on stdout (problems still go to stderr).
    command : str
        The ``paperstrain`` command named in stderr messages.
    local_nodes : sequence of NodeChoice, optional
        The nodes of ``local_strain_force.csv`` and of the local curves of
        ``force_strain.png`` (default: the centre node and the most strained one).

    Returns
    -------
    list of Path
        The files written or changed (``strain.csv`` first).

    Raises
    ------
    LocalStrainError
        A node of ``local_nodes`` outside the grid (before any file is written).
    """
    if rig is None:
        return []
    out = Path(out_dir)
    curves = _chosen_curves(rig, local_nodes, command)  # raises before any file is written
    _append_columns(out / "strain.csv", _extra_columns(rig))
    written = [out / "strain.csv", *_write_plates(rig, out)]
    say = (lambda *a: None) if quiet else print
    if rig.camera is not None:
        d = _extra_columns(rig)
        shift = np.hypot(d["camera_dy_px"], d["camera_dx_px"]).max()
        turn = np.abs(d["camera_rotation_deg"]).max()
        say(f"camera motion removed: up to {shift:.2f} px and {turn:.3f} deg at the sample")
    if rig.log is None:
        return written
    atomic_write(out / "sync.json", json.dumps(_sync_json(rig), indent=2).encode())
    _add_to_summary(out, {"time_shift": _shift_summary(rig)})
    atomic_write(out / "tensile.json", json.dumps(_tensile_json(rig), indent=2).encode())
    written += [out / "sync.json", out / "tensile.json"]
    if curves:
        atomic_write(out / "local_strain_force.csv", _local_csv(rig, curves))
        written.append(out / "local_strain_force.csv")
    _report_machine(rig, say, command)
    return written + _write_plots(rig, out, curves, say, command)


def _chosen_curves(
    rig: RigResult, local_nodes: Sequence[NodeChoice] | None, command: str
) -> list[LocalCurve]:
    """The local curves against force; none without a force, or when the default nodes do
    not fit the grid (the user's own nodes raise instead)."""
    if rig.force_n is None:
        return []
    try:
        nodes = DEFAULT_NODES if local_nodes is None else local_nodes
        return local_curves(rig.analysis, nodes, rig.force_n)
    except LocalStrainError as exc:
        if local_nodes is not None:
            raise
        # The default nodes on a grid too small for the strain base: the rest holds.
        print(f"paperstrain {command}: no local_strain_force.csv: {exc}", file=sys.stderr)
        return []


def _write_plates(rig: RigResult, out: Path) -> list[Path]:
    """``plates.npz``: each plate's corners and validity per frame, the camera motion."""
    plates = {}
    for name, track in (("fixed", rig.fixed), ("moving", rig.moving)):
        if track is not None:
            plates |= {f"{name}_corners_px": track.corners, f"{name}_valid": track.valid}
    if rig.camera is not None:
        plates["camera_matrix"] = np.array([np.asarray(t.params) for t in rig.camera])
    if not plates:
        return []
    buf = io.BytesIO()
    np.savez_compressed(buf, **plates)
    atomic_write(out / "plates.npz", buf.getvalue())
    return [out / "plates.npz"]


def _report_machine(rig: RigResult, say: Callable[[str], object], command: str) -> None:
    if rig.sync is not None and rig.sync.determined:
        s = rig.sync
        say(
            f"time shift dt = {s.dt:+.3f} s +- {s.dt_uncertainty:.3f} s "
            f"(residual {s.residual_rms_mm * 1000:.3g} um over {s.n_used} frames)"
        )
    elif rig.sync is not None:
        print(
            f"paperstrain {command}: time shift not determined ({rig.sync.problem}): no "
            "force, stress or tensile result; give --time-shift",
            file=sys.stderr,
        )
    if rig.tensile is not None:
        p = rig.tensile
        say(
            f"tensile strength {p.tensile_strength_kn_m:.4g} kN/m, stretch at break "
            f"{p.stretch_at_break_pct:.3g} %, TEA {p.tea_j_m2:.4g} J/m2"
        )
    else:
        print(
            f"paperstrain {command}: no tensile properties: {rig.tensile_error}", file=sys.stderr
        )


def _write_plots(
    rig: RigResult,
    out: Path,
    curves: list[LocalCurve],
    say: Callable[[str], object],
    command: str,
) -> list[Path]:
    from napari_paperstrain.workflow import (
        _rig_plots as _plots_machine,  # matplotlib is optional for the command line
    )

    try:
        plots = _plots_machine.write_plots(rig, out, curves)
    except ImportError:
        print(
            f"paperstrain {command}: matplotlib is not installed: sync.png and force_strain.png "
            "skipped (pip install matplotlib)",
            file=sys.stderr,
        )
        return []
    say("plots: " + ", ".join(p.name for p in plots))
    return plots
