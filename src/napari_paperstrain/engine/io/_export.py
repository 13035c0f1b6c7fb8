"""The full fields of an analysis for other tools: HDF5 (``fields.h5``) and VTK (ParaView).

``fields.h5`` (h5py, the ``export`` extra) holds, per frame and grid node ``[frame, row,
col]``, with a ``units`` and a ``description`` attribute on every dataset:
``positions_px`` and ``positions_mm`` (.., 2: y, x), ``displacement_mm`` (.., 2: y, x, eq. 5),
``displacement_gradient`` (.., 2, 2: ``d u_i / d X_j`` with i, j in (y, x)),
``strain/exx``, ``eyy``, ``exy`` (tensor shear), ``e1``, ``e2``, ``theta`` (rad) and
``rotation`` (rad), ``strain/eps_x``, ``eps_y`` (eq. 8), ``valid`` (uint8), ``flags``
(uint8, :func:`marker_flags`), ``strength`` (dot contrast); per frame ``frame``, ``file``,
``mean_strain_x``, ``mean_strain_y`` and ``time_s`` when the image times are known; the
root's attributes carry the engine version, the base ``m``, the pitch, the scale and the
grid's shape.

VTK: ``fields.pvd`` (a ParaView collection, one time step per frame) over
``vtk/frame_NNNN.vts``, XML StructuredGrid files in ASCII: the points are the nodes'
first-frame positions in mm (x, y, 0; a node lost in frame 0 at its row's and column's
mean), with point data ``displacement_mm`` (x, y, 0: "Warp By Vector" shows the deformed
grid), ``exx``, ``eyy``, ``exy``, ``e1``, ``e2``, ``eps_x``, ``eps_y``, ``valid``,
``flags`` and ``strength``; NaN where a node has no value.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from napari_paperstrain import __version__
from napari_paperstrain.engine._analysis import Analysis
from napari_paperstrain.engine.io._results import atomic_write
from napari_paperstrain.engine.io._results_tracking import marker_flags

__all__ = ["EXPORT_FORMATS", "displacement_gradient", "write_h5", "write_vtk"]

#: ``--export`` names: the HDF5 file, the VTK collection.
EXPORT_FORMATS = ("h5", "vtk")


def displacement_gradient(analysis: Analysis) -> np.ndarray:
    """``d u_i / d X_j`` per frame and node, (F, R, C, 2, 2) with i, j in (y, x).

    Rebuilt from the strain tensor and the rotation (:func:`~.strain.strain_tensor`): the
    symmetric part is the tensor, the antisymmetric part the rotation.

    Parameters
    ----------
    analysis : Analysis
        Its ``strain.tensor`` (``exx``, ``eyy``, ``exy``, ``rotation``) per frame and node.

    Returns
    -------
    ndarray of shape (F, R, C, 2, 2)
        The displacement gradient, rows and columns in (y, x) order.
    """
    t = analysis.strain.tensor
    exy, rot = t["exy"], t["rotation"]
    g = np.empty((*exy.shape, 2, 2))
    g[..., 0, 0], g[..., 1, 1] = t["eyy"], t["exx"]
    g[..., 0, 1], g[..., 1, 0] = exy + rot, exy - rot
    return g


def _fields(analysis: Analysis) -> dict[str, tuple[np.ndarray, str, str]]:
    s, t = analysis.strain, analysis.strain.tensor
    one = "1 (strain, a fraction)"
    fields = {
        "positions_px": (analysis.positions, "px", "dot centre (y, x) in the full frame"),
        "positions_mm": (s.positions_mm, "mm", "dot centre (y, x) on the sample"),
        "displacement_mm": (s.displacement_mm, "mm", "displacement (y, x) from frame 0"),
        "displacement_gradient": (
            displacement_gradient(analysis),
            "1",
            "d u_i / d X_j, i and j in (y, x)",
        ),
    }
    described = {
        "exx": "normal strain along x",
        "eyy": "normal strain along y",
        "exy": "tensor shear (half the engineering shear)",
        "e1": "major principal strain",
        "e2": "minor principal strain",
    }
    for key, what in described.items():
        fields[f"strain/{key}"] = (t[key], one, what)
    fields["strain/theta"] = (t["theta"], "rad", "angle of e1 from x towards y")
    fields["strain/rotation"] = (t["rotation"], "rad", "rigid rotation")
    fields["strain/eps_x"] = (s.eps_x, one, "eq. 8 along x, base 2m pitches")
    fields["strain/eps_y"] = (s.eps_y, one, "eq. 8 along y, base 2m pitches")
    fields["valid"] = (analysis.valid.astype(np.uint8), "1", "1: a trusted marker")
    fields["flags"] = (marker_flags(analysis), "1", "MarkerFlag bits (markers.csv flags)")
    fields["strength"] = (analysis.strength, "1", "dot contrast, a quality measure")
    return fields


def write_h5(
    analysis: Analysis,
    path: str | Path,
    names: Sequence[str] | None = None,
    times: np.ndarray | None = None,
) -> Path:
    """Write ``fields.h5`` (module docstring) through a temporary file.

    Parameters
    ----------
    analysis : Analysis
        The fields written.
    path : str or Path
        The file to write.
    names : sequence of str, optional
        The frame files' names, one per frame.
    times : ndarray of shape (F,), optional
        Image times, s.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ImportError
        h5py is not installed (``pip install napari-paperstrain[export]``).
    """
    import h5py  # the export extra: the core does not need it

    path = Path(path)
    names = list(names) if names is not None else [""] * analysis.n_frames
    buf = io.BytesIO()
    with h5py.File(buf, "w") as h5:
        h5.attrs.update({
            "engine_version": __version__, "base_m": analysis.params.base_m,
            "pitch_mm": analysis.params.pitch_mm, "scale_px_per_mm": analysis.scale_px_per_mm,
            "grid_rows": analysis.grid_shape[0], "grid_cols": analysis.grid_shape[1],
            "index": "[frame, grid_row, grid_col]",
        })  # fmt: skip
        for key, (values, unit, what) in _fields(analysis).items():
            d = h5.create_dataset(key, data=values, compression="gzip")
            d.attrs["units"], d.attrs["description"] = unit, what
        per_frame = {
            "frame": (np.arange(analysis.n_frames), "1"),
            "mean_strain_x": (analysis.strain.mean_x, "1"),
            "mean_strain_y": (analysis.strain.mean_y, "1"),
        }
        if times is not None:
            per_frame["time_s"] = (np.asarray(times, float), "s")
        for key, (values, unit) in per_frame.items():
            h5.create_dataset(key, data=values).attrs["units"] = unit
        h5.create_dataset("file", data=np.array(names, dtype=h5py.string_dtype()))
    atomic_write(path, buf.getvalue())
    return path


def _reference_points(analysis: Analysis) -> np.ndarray:
    """(R, C, 3) x, y, 0 in mm of frame 0; a node lost there at its row's/column's mean."""
    p0 = analysis.strain.positions_mm[0]
    y, x = p0[..., 0].copy(), p0[..., 1].copy()
    with np.errstate(all="ignore"):
        rows = np.nanmean(y, axis=1, keepdims=True)
        cols = np.nanmean(x, axis=0, keepdims=True)
    y = np.where(np.isfinite(y), y, np.broadcast_to(rows, y.shape))
    x = np.where(np.isfinite(x), x, np.broadcast_to(cols, x.shape))
    return np.nan_to_num(np.stack([x, y, np.zeros_like(x)], axis=-1))


def _ascii(values: np.ndarray) -> str:
    return " ".join("NaN" if not np.isfinite(v) else repr(float(v)) for v in values.ravel())


def _vts(points: np.ndarray, data: dict[str, np.ndarray]) -> bytes:
    n_rows, n_cols = points.shape[:2]
    # VTK's i runs fastest: grid columns are i (x), rows j (y); arrays are (R, C) in C order.
    extent = f"0 {n_cols - 1} 0 {n_rows - 1} 0 0"
    out = [
        '<?xml version="1.0"?>',
        '<VTKFile type="StructuredGrid" version="0.1" byte_order="LittleEndian">',
        f'<StructuredGrid WholeExtent="{extent}">',
        f'<Piece Extent="{extent}">',
        '<PointData Scalars="eyy" Vectors="displacement_mm">',
    ]
    for name, values in data.items():
        comps = values.shape[-1] if values.ndim == 3 else 1
        out.append(
            f'<DataArray type="Float64" Name={quoteattr(name)} NumberOfComponents="{comps}" '
            f'format="ascii">{_ascii(values)}</DataArray>'
        )
    out += [
        "</PointData>",
        "<Points>",
        f'<DataArray type="Float64" NumberOfComponents="3" format="ascii">{_ascii(points)}'
        "</DataArray>",
        "</Points>",
        "</Piece>",
        "</StructuredGrid>",
        "</VTKFile>",
    ]
    return ("\n".join(out) + "\n").encode()


def write_vtk(
    analysis: Analysis, folder: str | Path, times: np.ndarray | None = None
) -> list[Path]:
    """Write ``fields.pvd`` and ``vtk/frame_NNNN.vts`` into ``folder`` (module docstring).

    Parameters
    ----------
    analysis : Analysis
        The fields written.
    folder : str or Path
        The results folder.
    times : ndarray of shape (F,), optional
        Image times, s: the collection's time steps (frame numbers without them).

    Returns
    -------
    list of Path
        The collection first, then one file per frame.
    """
    folder = Path(folder)
    (folder / "vtk").mkdir(exist_ok=True)
    points = _reference_points(analysis)
    s, t = analysis.strain, analysis.strain.tensor
    flags = marker_flags(analysis)
    written, steps = [], []
    for f in range(analysis.n_frames):
        d = s.displacement_mm[f]
        data = {
            "displacement_mm": np.stack([d[..., 1], d[..., 0], np.zeros(d.shape[:2])], -1),
            **{k: t[k][f] for k in ("exx", "eyy", "exy", "e1", "e2")},
            "eps_x": s.eps_x[f],
            "eps_y": s.eps_y[f],
            "valid": analysis.valid[f].astype(float),
            "flags": flags[f].astype(float),
            "strength": analysis.strength[f],
        }
        path = folder / "vtk" / f"frame_{f:04d}.vts"
        atomic_write(path, _vts(points, data))
        written.append(path)
        when = float(times[f]) if times is not None else float(f)
        steps.append(f'<DataSet timestep="{when!r}" part="0" file="vtk/{path.name}"/>')
    pvd = "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "<Collection>", *steps, "</Collection>", "</VTKFile>",
    ])  # fmt: skip
    atomic_write(folder / "fields.pvd", (pvd + "\n").encode())
    return [folder / "fields.pvd", *written]
