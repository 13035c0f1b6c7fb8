"""``paperstrain analyze`` with reference plates and a machine log: added flags and columns.

A generated test (held two frames, then 1 % strain) between two plates, a camera that
drifts and turns, and a plain-CSV machine log whose clock runs 1.37 s ahead of the images.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.cli import main
from napari_paperstrain.engine.io import STRAIN_COLUMNS
from napari_paperstrain.engine.strain import COMPONENTS, centre_node, local_strain
from napari_paperstrain.workflow import LOCAL_COLUMNS

DT, INTERVAL, START = 1.37, 1.0, 3.0  # s: shift, frame interval, machine time of the start
STIFFNESS = 900.0  # N per mm of crosshead
WIDTH, THICKNESS = 15.0, 0.1  # mm


@pytest.fixture(scope="module")
def rig_run(tmp_path_factory):
    t = np.arange(8) * INTERVAL
    clamp_mm = 7.0  # rig_sequence's clamps: 7 pitches of 1 mm apart
    speed = 0.0125  # mm/s: 1 % strain at the last frame
    jaw = speed * np.maximum(t + DT - START, 0.0)
    seq = sp.rig_sequence(jaw / clamp_mm)
    np.testing.assert_allclose(seq.jaw_mm, jaw, atol=1e-12)  # the log below is this truth
    folder = tmp_path_factory.mktemp("rig")
    frames = folder / "frames"
    frames.mkdir()
    for i, frame in enumerate(seq.frames):
        tifffile.imwrite(frames / f"IMG_{i:03d}.tif", np.round(frame * 65535).astype(np.uint16))
    mt = np.arange(0.0, 12.0, 0.02)
    cross = speed * np.maximum(mt - START, 0.0)
    rows = [f"{a:.2f},{STIFFNESS * c:.5f},{c:.6f}" for a, c in zip(mt, cross, strict=True)]
    log = folder / "machine.csv"
    log.write_text("Time [s],Force [N],Crosshead [mm]\n" + "\n".join(rows) + "\n")
    return seq, frames, log, folder


def _box(region) -> str:
    return ",".join(f"{v:.1f}" for v in region)


def _args(seq, frames, log, out, *extra) -> list[str]:
    roi = ",".join(f"{v:.2f}" for v in seq.corners.ravel())
    return [
        "analyze", str(frames), "--roi", roi, "--res", str(seq.spec.res_px_per_mm),
        "--dot-mm", str(seq.spec.dot_mm), "--out", str(out), "--quiet",
        "--fixed-plate", _box(seq.fixed_region), "--moving-plate", _box(seq.moving_region),
        "--plate-pattern", "3,7", "--machine-log", str(log),
        "--frame-interval", str(INTERVAL), *extra,
    ]  # fmt: skip


def _strain_rows(out):
    with open(out / "strain.csv") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def test_analyze_with_plates_and_log_adds_columns_and_files(rig_run, tmp_path, capsys):
    seq, frames, log, _ = rig_run
    out = tmp_path / "out"
    args = _args(seq, frames, log, out, "--width-mm", str(WIDTH), "--thickness-mm", "0.1")
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "camera motion removed" in printed and "time shift dt" in printed
    names, rows = _strain_rows(out)
    # The contract's columns first and unchanged, the new ones after them.
    assert tuple(names[: len(STRAIN_COLUMNS)]) == STRAIN_COLUMNS
    for col in ("jaw_mm", "time_s", "force_n", "stress_mpa", "camera_rotation_deg"):
        assert col in names[len(STRAIN_COLUMNS) :]
    col = {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in names[2:]}
    # Strains as measured with the camera's motion removed (20 microstrain, the issue's).
    assert np.abs(col["mean_strain_y"] - seq.true_strain_y).max() < 20e-6
    assert np.abs(col["mean_strain_x"] - seq.true_strain_x).max() < 20e-6
    np.testing.assert_allclose(col["time_s"], np.arange(8) * INTERVAL)
    np.testing.assert_allclose(col["jaw_mm"], seq.jaw_mm, atol=2e-4)
    np.testing.assert_allclose(col["camera_rotation_deg"], np.linspace(0, 0.8, 8), atol=0.003)
    sync = json.loads((out / "sync.json").read_text())
    assert abs(sync["dt_s"] - DT) < 0.1 * INTERVAL  # the requirement
    assert sync["dt_uncertainty_s"] > 0 and sync["residual_rms_mm"] < 1e-3
    assert sync["time_source"] == "interval" and sync["frame_interval_s"] == INTERVAL
    # Force at each frame's synchronised time: the log's, within its dt error times the
    # force rate (900 N/mm x 0.0125 mm/s x 0.1 s = 1.1 N).
    truth = STIFFNESS * seq.jaw_mm
    np.testing.assert_allclose(col["force_n"], truth, atol=1.2)
    np.testing.assert_allclose(col["stress_mpa"], col["force_n"] / (WIDTH * THICKNESS))
    tensile = json.loads((out / "tensile.json").read_text())
    # F_max is the log's own largest sample within the frames' span: at most one log step
    # (0.02 s, 0.23 N) below the force interpolated at the last frame.
    step = STIFFNESS * 0.0125 * 0.02
    assert tensile["max_force_n"] == pytest.approx(col["force_n"].max(), abs=step)
    assert tensile["max_force_n"] <= col["force_n"].max() + 1e-9
    assert tensile["tensile_strength_kn_m"] == pytest.approx(tensile["max_force_n"] / WIDTH)
    assert tensile["stretch_at_break_pct"] == pytest.approx(100 * seq.true_strain_y[-1], abs=2e-3)
    assert tensile["width_mm"] == WIDTH and tensile["error"] is None
    plates = np.load(out / "plates.npz")
    assert plates["fixed_corners_px"].shape == (8, 3, 7, 2) and plates["moving_valid"].all()
    for name in ("sync.png", "force_strain.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Without --local-node: the centre node and the most strained one against force.
    local = _local_rows(out)
    assert [r["curve"] for r in local] == ["centre"] * 8 + ["max"] * 8
    with np.load(out / "fields.npz") as fields:
        centre = centre_node(fields)
    assert centre == (3, 3)  # 7 x 8 nodes: the first of the two nearest the centre
    assert {(int(r["node_row"]), int(r["node_col"])) for r in local[:8]} == {centre}


def _local_rows(out):
    with open(out / "local_strain_force.csv") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == LOCAL_COLUMNS
        return list(reader)


def test_local_nodes_against_force_in_the_csv_and_the_plot(rig_run, tmp_path):
    seq, frames, log, _ = rig_run
    out = tmp_path / "out"
    nodes = ["--local-node", "3,4", "--local-node", "4,5,2,2", "--local-node", "max"]
    assert main(_args(seq, frames, log, out, "--width-mm", str(WIDTH), *nodes)) == 0
    rows = _local_rows(out)
    assert len(rows) == 3 * 8
    curves = [rows[i : i + 8] for i in range(0, len(rows), 8)]
    assert [c[0]["curve"] for c in curves] == ["node", "region", "max"]
    heads = [tuple(int(c[0][k]) for k in ("node_row", "node_col", "last_row", "last_col"))
             for c in curves]  # fmt: skip
    assert heads[:2] == [(3, 4, 3, 4), (2, 2, 4, 5)]  # a region's corners sorted
    assert heads[2][:2] == heads[2][2:]
    _, strain_rows = _strain_rows(out)

    def column(table, key):
        return np.array([float(r[key]) if r[key] else np.nan for r in table])

    with np.load(out / "fields.npz") as fields:
        for curve, head in zip(curves, heads, strict=True):
            assert [int(r["frame"]) for r in curve] == list(range(8))
            # The force per frame is strain.csv's: the machine's at the synchronised time.
            np.testing.assert_array_equal(column(curve, "force_n"), column(strain_rows, "force_n"))
            np.testing.assert_array_equal(column(curve, "time_s"), np.arange(8) * INTERVAL)
            assert all(r["stress_mpa"] == "" for r in curve)  # no thickness given
            # The local strains are those of fields.npz at the node (repr: exactly).
            want, valid = local_strain(fields, head[:2], head[2:])
            for key in COMPONENTS:
                np.testing.assert_array_equal(column(curve, key), want[key], err_msg=key)
            np.testing.assert_array_equal(column(curve, "valid_nodes"), valid)
    # The truth: 1 % uniform strain. One node within 25 microstrain (18 measured, the
    # worst of all nodes), the mean over 12 nodes within 10 (5.1 measured with the
    # default subset correlation, 0.3 with the dot template on this synthetic paper).
    for curve, tol in zip(curves, (25e-6, 10e-6, 25e-6), strict=True):
        assert np.abs(column(curve, "eyy") - seq.true_strain_y).max() < tol
        assert np.abs(column(curve, "exx") - seq.true_strain_x).max() < tol
    assert (out / "force_strain.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_the_plots_are_skipped_with_a_message(
    rig_run, tmp_path, capsys, monkeypatch
):
    seq, frames, log, _ = rig_run
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if not installed
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    out = tmp_path / "out"
    assert main(_args(seq, frames, log, out, "--width-mm", str(WIDTH))) == 0
    assert "matplotlib is not installed" in capsys.readouterr().err
    assert (out / "sync.json").is_file() and not (out / "sync.png").exists()
    _, rows = _strain_rows(out)
    assert all(r["stress_mpa"] == "" for r in rows)  # no thickness: no stress


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--fixed-plate", "1,2,3"], "--fixed-plate '1,2,3': give 4 or 8 comma-separated"),
        (["--plate-pattern", "3"], "--plate-pattern '3': give 2 comma-separated"),
        (["--frame-interval", "-1"], "frame interval -1.0 s is not positive"),
        (["--log-columns", "Time"], "--log-columns 'Time': give TIME,FORCE,CROSSHEAD"),
        (["--local-node", "3"], "--local-node '3': give 2 or 4 comma-separated"),
        (["--local-node", "1.5,2"], "--local-node '1.5,2': give whole numbers >= 0"),
        (["--local-node", "7,0"], "node (7, 0) is outside the 7 x 8 grid"),
    ],
)
def test_bad_plate_and_log_flags_are_one_line_errors(rig_run, tmp_path, capsys, extra, message):
    seq, frames, log, _ = rig_run
    assert main(_args(seq, frames, log, tmp_path / "out", *extra)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("paperstrain analyze: error: ") and message in err
    assert len(err.splitlines()) == 1


def test_a_plate_region_without_a_board_is_named_in_the_error(rig_run, tmp_path, capsys):
    seq, frames, log, _ = rig_run
    (r0, c0), (r1, c1) = seq.corners.min(axis=0), seq.corners.max(axis=0)
    on_the_dots = f"{r0:.0f},{c0:.0f},{(r0 + r1) / 2:.0f},{(c0 + c1) / 2:.0f}"
    out = tmp_path / "out"
    assert main(_args(seq, frames, log, out, "--moving-plate", on_the_dots)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("paperstrain analyze: error: moving plate: no "), err
    assert "chessboard found in the plate region" in err and not out.exists()


def test_log_without_moving_plate_or_shift_is_refused(rig_run, tmp_path, capsys):
    seq, frames, log, _ = rig_run
    roi = ",".join(f"{v:.2f}" for v in seq.corners.ravel())
    args = ["analyze", str(frames), "--roi", roi, "--out", str(tmp_path / "o"), "--quiet"]
    assert main([*args, "--machine-log", str(log), "--frame-interval", "1"]) == 2
    assert "needs the moving plate" in capsys.readouterr().err
    assert main([*args, "--local-node", "3,4"]) == 2
    assert "--local-node needs --machine-log" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused, nothing written
    # A known shift instead of the moving plate: forces, but no sync to find; the log's
    # columns named by index.
    extra = ["--frame-interval", "1", "--time-shift", "1.37", "--log-columns", "0,1,2"]
    assert main([*args, "--machine-log", str(log), *extra]) == 0
    sync = json.loads((tmp_path / "o" / "sync.json").read_text())
    assert sync["dt_s"] == DT and sync["found"] is False
    assert sync["log_columns"] == {
        "time_s": "Time",
        "force_n": "Force",
        "crosshead_mm": "Crosshead",
    }


def test_one_region_for_both_plates_gives_no_force_without_a_shift(rig_run, tmp_path, capsys):
    # The moving plate's region given as the fixed one too: the jaw never moves against it,
    # so no shift is found, and no force at a made-up shift is written.
    seq, frames, log, _ = rig_run
    out = tmp_path / "same"
    args = _args(seq, frames, log, out, "--width-mm", str(WIDTH))
    args[args.index("--fixed-plate") + 1] = _box(seq.moving_region)
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "time shift not determined" in err and "--time-shift" in err
    sync = json.loads((out / "sync.json").read_text())
    assert sync["found"] is False and sync["determined"] is False and sync["problem"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["time_shift"]["determined"] is False
    assert summary["time_shift"]["forces_written"] is False
    names, _ = _strain_rows(out)
    assert "force_n" not in names and "stress_mpa" not in names
    tensile = json.loads((out / "tensile.json").read_text())
    assert tensile.get("max_force_n") is None and "not determined" in tensile["error"]
    assert not (out / "local_strain_force.csv").exists()
    assert not (out / "force_strain.png").exists()
    # With the shift given, the forces are written.
    assert main([*args, "--time-shift", str(DT)]) == 0
    names, _ = _strain_rows(out)
    assert "force_n" in names
    assert json.loads((out / "summary.json").read_text())["time_shift"]["determined"] is True


def test_a_log_whose_time_runs_backwards_is_refused_or_split(rig_run, tmp_path, capsys):
    # An earlier run of 300 rows before the test in one file: the clock resets at row 301.
    seq, frames, log, _ = rig_run
    rows = log.read_text().splitlines()
    earlier = [f"{0.02 * i:.2f},{30.0 + i:.5f},{0.004 * i:.6f}" for i in range(300)]
    both = tmp_path / "two_runs.csv"
    both.write_text("\n".join([rows[0], *earlier, *rows[1:]]) + "\n")
    out = tmp_path / "o"
    assert main(_args(seq, frames, both, out, "--width-mm", str(WIDTH))) == 2
    err = capsys.readouterr().err
    assert "runs backwards at data row 301" in err and "--log-segment" in err
    assert not out.exists()  # refused before the tracking
    assert main(_args(seq, frames, both, out, "--width-mm", str(WIDTH), "--log-segment",
                      "last")) == 0  # fmt: skip
    split = json.loads((out / "tensile.json").read_text())
    assert main(_args(seq, frames, log, tmp_path / "plain", "--width-mm", str(WIDTH))) == 0
    plain = json.loads((tmp_path / "plain" / "tensile.json").read_text())
    assert split == plain


def test_matplotlib_is_imported_only_to_draw_the_plots():
    # The engine never needs it, and the CLI loads it only when it writes a plot.
    code = (
        "import sys, napari_paperstrain.cli._main, napari_paperstrain.engine.rig._apply, "
        "napari_paperstrain.workflow._rig, napari_paperstrain.workflow._rig_plots\n"
        "print(any(m.split('.')[0] == 'matplotlib' for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
