"""``paperstrain analyze --static-frames --gauge --export``: noise floor, uncertainty, strain
rate, gauges, HDF5 and VTK, on a generated test between two plates (four frames at rest,
then 1 % strain over six frames) with a plain-CSV machine log."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.cli import main
from napari_paperstrain.engine.io import STRAIN_COLUMNS

INTERVAL, REST = 1.0, 4
CLAMP_MM = 7.0  # rig_sequence's clamps: 7 pitches of 1 mm apart


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    eps = np.concatenate([np.zeros(REST), np.linspace(0.0, 0.01, 7)[1:]])
    seq = sp.rig_sequence(eps)
    folder = tmp_path_factory.mktemp("outputs")
    frames = folder / "frames"
    frames.mkdir()
    for i, frame in enumerate(seq.frames):
        tifffile.imwrite(frames / f"IMG_{i:03d}.tif", np.round(frame * 65535).astype(np.uint16))
    roi = ",".join(f"{v:.2f}" for v in seq.corners.ravel())
    box = lambda r: ",".join(f"{v:.1f}" for v in r)  # noqa: E731
    out = folder / "out"
    args = [
        "analyze", str(frames), "--roi", roi, "--res", str(seq.spec.res_px_per_mm),
        "--dot-mm", str(seq.spec.dot_mm), "--out", str(out), "--quiet",
        "--fixed-plate", box(seq.fixed_region), "--moving-plate", box(seq.moving_region),
        "--plate-pattern", "3,7", "--frame-interval", str(INTERVAL),
        "--static-frames", str(REST), "--export", "h5,vtk", "--gauge", "0,3:6,3",
    ]  # fmt: skip
    assert main(args) == 0
    return seq, out, args


def _csv(path):
    with open(path) as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def _col(rows, name):
    return np.array([float(r[name]) if r[name] else np.nan for r in rows])


def test_strain_csv_gets_the_bottom_row_uncertainty_and_rate(lab):
    seq, out, _ = lab
    names, rows = _csv(out / "strain.csv")
    assert tuple(names[: len(STRAIN_COLUMNS)]) == STRAIN_COLUMNS
    assert "bottom_row_dy_mm" not in STRAIN_COLUMNS  # appended after the rig's columns
    assert names[-3:] == ["strain_rate_y_per_s", "mean_strain_y_u", "mean_strain_x_u"]
    np.testing.assert_array_equal(_col(rows, "bottom_row_dy_mm"), _col(rows, "jaw_slip_mm"))
    rate = _col(rows, "strain_rate_y_per_s")
    truth = np.gradient(seq.true_strain_y, INTERVAL * np.arange(len(rows)))
    np.testing.assert_allclose(rate, truth, atol=1e-5)  # 1/s; measured 4.6e-7
    noise = json.loads((out / "summary.json").read_text())["noise_floor"]
    static = noise["static_frames"]
    assert static["source"] == "static frames" and static["frames"] == REST
    u = _col(rows, "mean_strain_y_u")
    assert u[0] == 0 and np.all(u[1:] == pytest.approx(1e-6 * static["strain_y_microstrain"]))
    # Rendered frames without sensor noise, measured: markers 0.06 um, Sy 0.12 microstrain.
    assert 0 < static["position_um"] < 0.5 and 0 < static["strain_y_microstrain"] < 2
    assert static["local_strain_microstrain"] > static["strain_y_microstrain"]  # fewer dots
    plate = noise["fixed_plate"]
    assert plate["source"] == "fixed plate" and plate["frames"] == len(rows)
    # Measured: corners 0.016 um after the fitted motion, the board 0.9 microstrain over
    # its 1.33 mm (two 12 px squares at 18 px/mm).
    assert 0 < plate["position_um"] < 0.5 and 0 < plate["strain_y_microstrain"] < 5
    assert plate["length_mm"] == pytest.approx(24 / 18, rel=1e-3)


def test_the_gauge_measures_the_tensile_strain(lab):
    seq, out, _ = lab
    names, rows = _csv(out / "gauges.csv")
    assert names == ["frame", "file", "gauge", "row1", "col1", "row2", "col2", "length0_mm",
                     "length_mm", "strain"]  # fmt: skip
    assert [int(r["frame"]) for r in rows] == list(range(len(seq.frames)))
    assert float(rows[0]["length0_mm"]) == pytest.approx(6.0, abs=0.01)  # 6 pitches of 1 mm
    # Measured: within 3.4e-6 of the rendered strain.
    np.testing.assert_allclose(_col(rows, "strain"), seq.true_strain_y, atol=2e-5)


def test_hdf5_holds_the_fields_with_units(lab):
    h5py = pytest.importorskip("h5py")
    _, out, _ = lab
    with np.load(out / "fields.npz") as npz, h5py.File(out / "fields.h5") as h5:
        assert h5.attrs["base_m"] == 2 and h5.attrs["index"] == "[frame, grid_row, grid_col]"
        np.testing.assert_array_equal(h5["positions_px"][()], npz["positions_px"])
        np.testing.assert_array_equal(h5["strain/eyy"][()], npz["eyy"])
        np.testing.assert_array_equal(h5["valid"][()].astype(bool), npz["valid"])
        np.testing.assert_array_equal(h5["flags"][()], npz["flags"])
        g = h5["displacement_gradient"][()]
        np.testing.assert_allclose(g[..., 0, 0], npz["eyy"])
        np.testing.assert_allclose(g[..., 1, 1], npz["exx"])
        np.testing.assert_allclose(0.5 * (g[..., 0, 1] + g[..., 1, 0]), npz["exy"])
        assert h5["displacement_mm"].attrs["units"] == "mm"
        assert h5["strain/theta"].attrs["units"] == "rad"
        assert list(h5["time_s"][()]) == list(INTERVAL * np.arange(len(h5["frame"])))
        assert h5["file"][0].decode() == "IMG_000.tif"


def _arrays(piece):
    return {
        a.get("Name"): np.array([float(v) for v in a.text.split()])
        for a in piece.iter("DataArray")
    }


def test_vtk_structured_grids_read_back(lab):
    _, out, _ = lab
    steps = ET.parse(out / "fields.pvd").getroot().findall("./Collection/DataSet")
    with np.load(out / "fields.npz") as npz:
        eyy, valid, pos = npz["eyy"], npz["valid"], npz["positions_px"]
    assert len(steps) == eyy.shape[0]
    n_rows, n_cols = eyy.shape[1:]
    for f in (0, len(steps) - 1):
        root = ET.parse(out / steps[f].get("file")).getroot()
        assert float(steps[f].get("timestep")) == f * INTERVAL
        grid = root.find("StructuredGrid")
        assert grid.get("WholeExtent") == f"0 {n_cols - 1} 0 {n_rows - 1} 0 0"
        arrays = _arrays(root)
        np.testing.assert_array_equal(arrays["eyy"], eyy[f].ravel())  # NaN equal to NaN
        np.testing.assert_array_equal(arrays["valid"], valid[f].ravel())
        points = arrays[None].reshape(n_rows, n_cols, 3)
        assert np.all(np.isfinite(points)) and np.all(points[..., 2] == 0)
        # x grows along a row, y down the columns, 1 mm apart (the pitch).
        assert np.median(np.diff(points[..., 0], axis=1)) == pytest.approx(1.0, abs=0.01)
        assert np.median(np.diff(points[..., 1], axis=0)) == pytest.approx(1.0, abs=0.01)
        disp = arrays["displacement_mm"].reshape(n_rows, n_cols, 3)
        assert np.nanmax(np.abs(disp[..., :2])) < 0.1 and pos.shape[0] == len(steps)


def test_bad_output_flags_are_one_line_errors(lab, tmp_path, capsys):
    _, _, args = lab
    out = args.index("--out") + 1
    for flag, value, message in (
        ("--export", "csv", "--export 'csv': give h5, vtk"),
        ("--static-frames", "2", "--static-frames 2: give 3 or more"),
        ("--gauge", "0,3", "--gauge '0,3': give R1,C1:R2,C2"),
    ):
        bad = [*args]
        bad[out] = str(tmp_path / "never")
        bad[bad.index(flag) + 1] = value
        assert main(bad) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
        assert not (tmp_path / "never").exists()
