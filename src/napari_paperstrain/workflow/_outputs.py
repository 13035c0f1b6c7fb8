"""Results beyond the standard files: noise floor, strain uncertainty and rate, gauges,
exports (``paperstrain analyze``'s ``--static-frames``, ``--gauge`` and ``--export``).

Added to ``strain.csv``, after every other column (the standard ones, then the rig's):
``bottom_row_dy_mm`` (the values of ``jaw_slip_mm``, named for what they are: the bottom
row's y displacement) always; ``strain_rate_y_per_s`` (d mean_strain_y / dt, central
differences over the image times) when the image times are known; ``mean_strain_y_u`` and
``mean_strain_x_u`` (the standard uncertainty of one frame's mean strains, 0 at frame 0)
when a noise floor is known. summary.json gets ``noise_floor``: ``static_frames`` (the
first N frames at rest, :func:`~napari_paperstrain.engine.strain.static_noise`) and
``fixed_plate`` (:func:`~napari_paperstrain.engine.rig.plate_noise`), each a
:class:`~napari_paperstrain.engine.strain.NoiseFloor` or null; the uncertainty columns come
from the static frames when given, else from the fixed plate scaled to the grid's height
(strain noise goes as one over the length it is measured over).

``gauges.csv`` (``--gauge R1,C1:R2,C2``, repeatable): a virtual extensometer between two
nodes, one row per gauge per frame: ``frame``, ``file``, ``gauge`` (0-based), ``row1``,
``col1``, ``row2``, ``col2``, ``length0_mm`` (frame 0's distance), ``length_mm``,
``strain`` (length / length0 - 1; empty where either node is lost).

``--export h5,vtk``: ``fields.h5`` and ``fields.pvd`` with ``vtk/`` (:mod:`engine.io`'s
:func:`~napari_paperstrain.engine.io.write_h5`, :func:`~napari_paperstrain.engine.io.write_vtk`).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import Analysis, PaperStrainError
from napari_paperstrain.engine.io import EXPORT_FORMATS, atomic_write, write_h5, write_vtk
from napari_paperstrain.engine.rig import RigResult, plate_noise
from napari_paperstrain.engine.strain import NoiseFloor, static_noise

__all__ = ["GAUGE_COLUMNS", "OUTPUT_FILES", "OutputOptions", "gauge_strains", "write_outputs"]

#: Every file (and the ``vtk`` folder) :func:`write_outputs` may add.
OUTPUT_FILES = ("gauges.csv", "fields.h5", "fields.pvd", "vtk")

GAUGE_COLUMNS = ("frame", "file", "gauge", "row1", "col1", "row2", "col2", "length0_mm",
                 "length_mm", "strain")  # fmt: skip

Gauge = tuple[int, int, int, int]


@dataclass(frozen=True)
class OutputOptions:
    """The extra results asked for (module docstring).

    Attributes
    ----------
    static_frames : int or None
        ``--static-frames N``: the first N frames show the sample at rest.
    export : tuple of str
        ``--export``: some of :data:`~napari_paperstrain.engine.io.EXPORT_FORMATS`.
    gauges : tuple of (int, int, int, int)
        ``--gauge``: (row1, col1, row2, col2) grid nodes.
    """

    static_frames: int | None = None
    export: tuple[str, ...] = ()
    gauges: tuple[Gauge, ...] = ()

    def check(self, analysis: Analysis) -> None:
        """Refuse what cannot fit this analysis before any file is written."""
        if self.static_frames is not None:
            static_noise(analysis, self.static_frames)
        bad = sorted(set(self.export) - set(EXPORT_FORMATS))
        if bad:
            raise PaperStrainError(f"--export {bad[0]!r}: give h5, vtk or h5,vtk")
        rows, cols = analysis.grid_shape
        for g in self.gauges:
            if not (0 <= g[0] < rows and 0 <= g[2] < rows and 0 <= g[1] < cols
                    and 0 <= g[3] < cols) or g[:2] == g[2:]:  # fmt: skip
                raise PaperStrainError(
                    f"--gauge {g[0]},{g[1]}:{g[2]},{g[3]}: give two different nodes of the "
                    f"{rows} x {cols} grid (0-based row,col as in markers.csv)"
                )


def gauge_strains(analysis: Analysis, gauge: Gauge) -> tuple[np.ndarray, np.ndarray]:
    """A virtual extensometer's length (mm) per frame and its strain from frame 0."""
    p = analysis.strain.positions_mm
    r1, c1, r2, c2 = gauge
    length = np.linalg.norm(p[:, r2, c2] - p[:, r1, c1], axis=-1)
    return length, length / length[0] - 1.0


def _noise(analysis: Analysis, rig: RigResult | None, options: OutputOptions) -> dict:
    floors: dict[str, NoiseFloor | None] = {"static_frames": None, "fixed_plate": None}
    if options.static_frames is not None:
        floors["static_frames"] = static_noise(analysis, options.static_frames)
    if rig is not None and rig.fixed is not None and rig.camera is not None:
        floors["fixed_plate"] = plate_noise(rig.fixed, rig.camera, analysis.scale_px_per_mm)
    return floors


def _uncertainty(analysis: Analysis, floors: dict) -> tuple[np.ndarray, np.ndarray] | None:
    static, plate = floors["static_frames"], floors["fixed_plate"]
    if static is not None:
        uy, ux = static.strain_y_microstrain, static.strain_x_microstrain
    elif plate is not None:
        p0 = analysis.strain.positions_mm[0]
        height = float(np.nanmax(p0[..., 0]) - np.nanmin(p0[..., 0]))
        width = float(np.nanmax(p0[..., 1]) - np.nanmin(p0[..., 1]))
        uy = plate.strain_y_microstrain * plate.length_mm / height
        ux = plate.strain_x_microstrain * plate.length_mm / width
    else:
        return None
    first = np.zeros(analysis.n_frames)
    first[1:] = 1.0  # frame 0 is the reference: its strain is 0 by definition
    return 1e-6 * uy * first, 1e-6 * ux * first


def _fmt(value: float) -> str:
    return repr(float(value)) if np.isfinite(value) else ""


def _append(path: Path, cols: dict[str, np.ndarray]) -> None:
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        rows = list(csv.reader(f))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(rows[0] + list(cols))
    for i, row in enumerate(rows[1:]):
        writer.writerow(row + [_fmt(v[i]) for v in cols.values()])
    atomic_write(path, buf.getvalue().encode("utf-8", "surrogateescape"))


def _gauges_csv(analysis: Analysis, gauges: Sequence[Gauge], names: Sequence[str]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(GAUGE_COLUMNS)
    for k, g in enumerate(gauges):
        length, strain = gauge_strains(analysis, g)
        for f in range(analysis.n_frames):
            writer.writerow((f, names[f], k, *g, _fmt(length[0]), _fmt(length[f]),
                             _fmt(strain[f])))  # fmt: skip
    return buf.getvalue().encode("utf-8", "surrogateescape")


def write_outputs(
    folder: Path,
    analysis: Analysis,
    rig: RigResult | None,
    names: Sequence[str],
    options: OutputOptions | None = None,
) -> list[Path]:
    """Add the extra columns, summary entries and files to the results in ``folder``.

    Returns
    -------
    list of Path
        The files written or changed.

    Raises
    ------
    PaperStrainError
        Options that do not fit the analysis (:meth:`OutputOptions.check`).
    ImportError
        ``--export h5`` without h5py.
    """
    options = options or OutputOptions()
    options.check(analysis)
    folder = Path(folder)
    times = rig.time_s if rig is not None else None
    # After every column that existed before it (the rig's included): readers by position
    # keep theirs.
    cols = {"bottom_row_dy_mm": analysis.slip_mm}
    if times is not None and len(times) == analysis.n_frames and analysis.n_frames > 1:
        cols["strain_rate_y_per_s"] = np.gradient(analysis.strain.mean_y, times)
    floors = _noise(analysis, rig, options)
    u = _uncertainty(analysis, floors)
    if u is not None:
        cols["mean_strain_y_u"], cols["mean_strain_x_u"] = u
    written = []
    if cols:
        _append(folder / "strain.csv", cols)
        written.append(folder / "strain.csv")
    if any(v is not None for v in floors.values()):
        path = folder / "summary.json"
        data = json.loads(path.read_text())
        data["noise_floor"] = {k: v and v.to_dict() for k, v in floors.items()}
        atomic_write(path, json.dumps(data, indent=2).encode())
        written.append(path)
    if options.gauges:
        atomic_write(folder / "gauges.csv", _gauges_csv(analysis, options.gauges, names))
        written.append(folder / "gauges.csv")
    if "h5" in options.export:
        written.append(write_h5(analysis, folder / "fields.h5", names, times))
    if "vtk" in options.export:
        written += write_vtk(analysis, folder, times)
    return written
