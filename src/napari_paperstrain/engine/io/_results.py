"""The files of an analysis: markers.csv, strain.csv, summary.json and fields.npz.

These names and columns are a contract other tools rely on (the CLI's ``--out DIR``):

``markers.csv``
    One row per marker per frame: ``frame`` (0-based), ``file``, ``grid_row``,
    ``grid_col``, ``y_px``, ``x_px``, ``y_mm``, ``x_mm``, ``dy_mm``, ``dx_mm`` (eq. 5),
    ``valid`` (1/0), ``strength`` (dot contrast, a quality measure), ``flags`` (what
    tracking saw: an integer, the sum of the :class:`~.track.MarkerFlag` bits, 0 for a
    clean marker; see :func:`marker_flags`), then ``zncc`` (the marker's subset
    correlation with frame 0, ``--refine correlation``) and ``sigma_px`` (its
    displacement's std, px, the RMS of row and col), both empty where the marker was
    not measured by correlation (frame 0, the dots' fallback, other ``--refine``).
    Invalid markers have empty coordinates.
``strain.csv``
    One row per frame: ``frame``, ``file``, ``mean_strain_x``, ``mean_strain_y``
    (fractions), ``mean_strain_xy`` (tensor shear), ``poisson`` (eq. 9),
    ``jaw_slip_mm`` (the bottom dot row's y displacement: the jaw's slip plus the paper's
    own stretch between the jaw and that row), ``valid_markers``, ``used_in_fit`` (1/0);
    the workflow appends ``bottom_row_dy_mm`` (the same values as ``jaw_slip_mm``, named
    for what they are) after the rig's columns.
``summary.json``
    Parameters given and used, estimated RES and dot size, the Poisson fit (``nu0`` is
    nu at zero strain), markers found, missing and lost; ``break_frame`` (the frame at
    which the sample broke, or from which no marker was found again; null if neither),
    ``last_valid_frame``, ``gaps`` (markers lost for some frames: ``grid_row``,
    ``grid_col``, ``first_lost_frame``, ``recovered_frame``, null if never found again)
    and ``reregistered_frames`` (``frame`` and the grid's ``shift_px`` (rows, cols) where
    the whole grid was matched afresh after a jump).
``fields.npz``
    Arrays indexed [frame, grid_row, grid_col]: ``eps_x``, ``eps_y`` (eq. 8), ``exx``,
    ``eyy``, ``exy``, ``e1``, ``e2``, ``theta``, ``positions_px`` (.., 2), ``valid``,
    ``flags`` (uint8, as in markers.csv); ``profile_distance_mm`` (R,), ``profile_y`` and
    ``profile_x`` (F, R); ``zncc`` and ``sigma_px`` (.., 2: row, col), NaN where not
    measured by correlation.

:func:`read_tracking` rebuilds the tracking report from fields.npz and summary.json, so
that results read back from disk write the very same files again.

Every file is written to a temporary name in the same folder and renamed, so a crash
never leaves a half-written result.
"""

from __future__ import annotations

import csv
import io
import json
import os
import uuid
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from napari_paperstrain import __version__
from napari_paperstrain.engine._analysis import Analysis
from napari_paperstrain.engine.io._results_tracking import (
    analysis_warnings,
    break_frame,
    marker_flags,
    read_tracking,
    suspect_first_dots,
    tracking_summary,
)
from napari_paperstrain.engine.strain import grid_load_angle

__all__ = [
    "MARKER_COLUMNS",
    "STRAIN_COLUMNS",
    "analysis_warnings",
    "atomic_write",
    "break_frame",
    "marker_flags",
    "read_tracking",
    "summary",
    "write_results",
]

#: The columns of ``markers.csv``, in order (new ones go at the end).
MARKER_COLUMNS = (
    "frame",
    "file",
    "grid_row",
    "grid_col",
    "y_px",
    "x_px",
    "y_mm",
    "x_mm",
    "dy_mm",
    "dx_mm",
    "valid",
    "strength",
    "flags",
    "zncc",
    "sigma_px",
)
#: The standard columns of ``strain.csv``, in order; the rig's follow them.
STRAIN_COLUMNS = (
    "frame",
    "file",
    "mean_strain_x",
    "mean_strain_y",
    "mean_strain_xy",
    "poisson",
    "jaw_slip_mm",
    "valid_markers",
    "used_in_fit",
)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder.

    Parameters
    ----------
    path : Path
        The file to write; a reader sees either its previous content or ``data``, whole.
    data : bytes
        The content.
    """
    path = Path(path)
    # Not mkstemp: its files are 0600, so results on a shared lab disk would be the
    # writer's alone. Created with 0666, the umask gives the mode any new file gets.
    while True:
        tmp = path.parent / f".{path.name}.{uuid.uuid4().hex[:12]}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _fmt(value: float) -> str:
    return "" if not np.isfinite(value) else repr(float(value))


def _csv_bytes(header: Sequence[str], rows: Iterable[Sequence]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    # A frame name the file system gave as bytes that are not UTF-8 (an old card, a
    # Windows share) is written back as those very bytes.
    return buf.getvalue().encode("utf-8", "surrogateescape")


def _correlation_fields(a: Analysis) -> dict[str, np.ndarray]:
    """fields.npz's ``zncc`` (F, R, C) and ``sigma_px`` (F, R, C, 2), NaN without them."""
    nan = np.full(a.valid.shape, np.nan)
    zncc = nan if a.zncc is None else a.zncc
    sigma = np.stack([nan, nan], axis=-1) if a.sigma_px is None else a.sigma_px
    return {"zncc": zncc, "sigma_px": sigma}


def _marker_rows(a: Analysis, names: Sequence[str], flags: np.ndarray) -> Iterator[tuple]:
    pos_mm = a.strain.positions_mm
    disp = a.strain.displacement_mm
    n_rows, n_cols = a.grid_shape
    fields = _correlation_fields(a)
    zncc, sigma = fields["zncc"], np.sqrt(np.mean(fields["sigma_px"] ** 2, axis=-1))
    for f in range(a.n_frames):
        for r in range(n_rows):
            for c in range(n_cols):
                ok = bool(a.valid[f, r, c])
                yield (
                    f,
                    names[f],
                    r,
                    c,
                    _fmt(a.positions[f, r, c, 0]),
                    _fmt(a.positions[f, r, c, 1]),
                    _fmt(pos_mm[f, r, c, 0]),
                    _fmt(pos_mm[f, r, c, 1]),
                    _fmt(disp[f, r, c, 0]),
                    _fmt(disp[f, r, c, 1]),
                    int(ok),
                    _fmt(a.strength[f, r, c]) if ok else "",
                    int(flags[f, r, c]),
                    _fmt(zncc[f, r, c]) if ok and np.isfinite(zncc[f, r, c]) else "",
                    _fmt(sigma[f, r, c]) if ok and np.isfinite(sigma[f, r, c]) else "",
                )


def _strain_rows(a: Analysis, names: Sequence[str]) -> Iterator[tuple]:
    used = set(a.fit.frames.tolist())
    for f in range(a.n_frames):
        yield (
            f,
            names[f],
            _fmt(a.strain.mean_x[f]),
            _fmt(a.strain.mean_y[f]),
            _fmt(a.strain.mean_xy[f]),
            _fmt(a.poisson[f]),
            _fmt(a.slip_mm[f]),
            int(a.valid[f].sum()),
            int(f in used),
        )


def _nan_to_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def summary(a: Analysis, names: Sequence[str]) -> dict:
    """The summary.json content as a dict.

    Parameters
    ----------
    a : Analysis
        The analysis.
    names : sequence of str
        One file name per frame, as in the ``file`` column of ``markers.csv``.

    Returns
    -------
    dict
        What ``summary.json`` holds: the engine version, the parameters given and used,
        RES (detection and scale) and dot size with whether they were estimated, the ROI
        corners and grid shape, markers found, missing, suspect and lost per frame, the
        corrections, the Poisson fit (``nu0`` and its standard error, slope, R^2, frames),
        the largest mean strain, the final jaw slip and :func:`tracking_summary`.
    """
    first = a.first
    lost = (a.valid[0][None] & ~a.valid).sum(axis=(1, 2))
    angle = grid_load_angle(a.strain)  # the grid's angle to the principal stretch
    return {
        "engine_version": __version__,
        "frames": a.n_frames,
        "files": list(names),
        "parameters_given": a.params.to_dict(),
        "res_px_per_mm_detection": first.res_px_per_mm,
        "res_estimated": first.res_estimated,
        "scale_px_per_mm": a.scale_px_per_mm,
        "dot_mm": first.dot_mm,
        "dot_estimated": first.dot_estimated,
        "pitch_mm": a.params.pitch_mm,
        "threshold": first.threshold,
        "base_m": a.params.base_m,
        "roi_corners_px": first.corners.tolist(),
        "grid_rows": a.grid_shape[0],
        "grid_cols": a.grid_shape[1],
        "markers_found": int(a.valid[0].sum()),
        "markers_missing_first_frame": first.assignment.missing,
        "suspect_dots": [list(rc) for rc in suspect_first_dots(a)],
        "markers_lost_per_frame": lost.tolist(),
        "markers_valid_last_frame": int(a.valid[-1].sum()),
        "corrections": {
            "deleted": [list(d) for d in a.corrections.deleted],
            "forced": [list(f) for f in a.corrections.forced],
        },
        "poisson_fit": {
            "nu0": _nan_to_none(a.fit.intercept),
            "slope": _nan_to_none(a.fit.slope),
            "r_squared": _nan_to_none(a.fit.r_squared),
            "nu0_stderr": _nan_to_none(a.fit.intercept_stderr),
            "frames": a.fit.frames.tolist(),
            "min_strain_fraction": a.params.min_strain_fraction,
        },
        "max_mean_strain_y": _nan_to_none(np.nanmax(np.abs(a.strain.mean_y))),
        "final_jaw_slip_mm": _nan_to_none(a.slip_mm[-1]),
        **tracking_summary(a),
        "grid_load_angle_deg": None if angle is None else round(angle.angle_deg, 3),
    }


def write_results(
    analysis: Analysis, out_dir: str | Path, names: Sequence[str] | None = None
) -> dict[str, Path]:
    """Write the four result files into ``out_dir`` (created if needed).

    Parameters
    ----------
    analysis : Analysis
        What :func:`analyze` returned.
    out_dir : str or Path
        The results folder, created if needed; each file is written to a temporary
        file beside it and renamed over it, so a reader never sees half a file.
    names : sequence of str, optional
        The frame file names, for the ``file`` columns (empty when omitted).

    Returns
    -------
    dict
        File role (``"markers"``, ``"strain"``, ``"summary"``, ``"fields"``) to path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(names) if names is not None else [""] * analysis.n_frames
    paths = {
        k: out / v
        for k, v in (
            ("markers", "markers.csv"),
            ("strain", "strain.csv"),
            ("summary", "summary.json"),
            ("fields", "fields.npz"),
        )
    }
    flags = marker_flags(analysis)
    rows = _marker_rows(analysis, names, flags)
    atomic_write(paths["markers"], _csv_bytes(MARKER_COLUMNS, rows))
    atomic_write(paths["strain"], _csv_bytes(STRAIN_COLUMNS, _strain_rows(analysis, names)))
    text = json.dumps(summary(analysis, names), indent=2)
    atomic_write(paths["summary"], text.encode())
    buf = io.BytesIO()
    t = analysis.strain.tensor
    np.savez_compressed(
        buf,
        eps_x=analysis.strain.eps_x,
        eps_y=analysis.strain.eps_y,
        exx=t["exx"],
        eyy=t["eyy"],
        exy=t["exy"],
        e1=t["e1"],
        e2=t["e2"],
        theta=t["theta"],
        positions_px=analysis.positions,
        valid=analysis.valid,
        flags=flags,
        profile_distance_mm=analysis.profile_distance_mm,
        profile_y=analysis.profile_y,
        profile_x=analysis.profile_x,
        **_correlation_fields(analysis),
    )
    atomic_write(paths["fields"], buf.getvalue())
    return paths
