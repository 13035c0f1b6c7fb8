"""Bad values give one line naming the flag, field, node or file, never a traceback.

Out-of-range scales (``--res inf``), non-integer node and board counts, forced positions
off the image, corrections outside the grid, every node deleted, a non-finite ROI corner
and machine logs whose columns or units cannot be read: each is refused before any file
is written, with one line that says what to do (exit status 2 from the command line).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from _frames import write_tiffs
from napari_paperstrain.cli import main, run_one
from napari_paperstrain.engine import (
    DOT_MM,
    PITCH_MM,
    RES_PX_PER_MM,
    MachineError,
    Parameters,
    analyze,
    setup_first_frame,
    synth,
)
from napari_paperstrain.engine.detect import refine_subpixel
from napari_paperstrain.engine.grid import Corrections, order_corners
from napari_paperstrain.engine.io import read_machine_log
from napari_paperstrain.project import new_project, save_project

LOG = "time [s];force [N];crosshead [mm]\n" + "".join(
    f"{i * 0.5};{i * 1.5};{i * 0.1}\n" for i in range(40)
)


@pytest.fixture(scope="module")
def seq():
    return synth.demo_sequence(n_frames=3)


@pytest.fixture(scope="module")
def folder(seq, tmp_path_factory):
    return write_tiffs(seq.frames, tmp_path_factory.mktemp("bad") / "frames")


def _roi(corners) -> str:
    return ",".join(f"{v:.2f}" for v in np.asarray(corners).ravel())


def _params(seq, **kw) -> Parameters:
    return Parameters(res_px_per_mm=seq.res_px_per_mm, dot_mm=seq.dot_mm, **kw)


def _cli_error(capsys, argv: list[str]) -> str:
    """The one stderr line of a refused command (exit status 2)."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"paperstrain {argv[0]}: error: "), err
    return err


# -- Parameters: scales within bounds no paper test leaves --------------------------------


@pytest.mark.parametrize(
    ("field", "flag", "value"),
    [
        ("res_px_per_mm", "--res", float("inf")),
        ("res_px_per_mm", "--res", float("nan")),
        ("res_px_per_mm", "--res", 1e300),
        ("res_px_per_mm", "--res", 2e5),
        ("res_px_per_mm", "--res", 1e-300),
        ("res_px_per_mm", "--res", -1.0),
        ("res_px_per_mm", "--res", "22"),
        ("pitch_mm", "--pitch-mm", 1e-300),
        ("pitch_mm", "--pitch-mm", 1e300),
        ("pitch_mm", "--pitch-mm", float("inf")),
        ("pitch_mm", "--pitch-mm", float("nan")),
        ("pitch_mm", "--pitch-mm", 0.0),
        ("dot_mm", "--dot-mm", 1e-300),
        ("dot_mm", "--dot-mm", float("inf")),
        ("dot_mm", "--dot-mm", float("nan")),
        ("dot_mm", "--dot-mm", 1.0),  # not below the pitch of 1 mm
    ],
)
def test_parameters_refuse_scales_out_of_bounds(field, flag, value):
    with pytest.raises(ValueError, match=r"^invalid parameter: ") as info:
        Parameters(**{field: value})
    message = str(info.value)
    assert "\n" not in message and f"{field} ({flag}) must be a number from" in message


def test_parameters_take_the_bounds_and_numpy_numbers():
    lo, hi = RES_PX_PER_MM
    assert Parameters(res_px_per_mm=hi).res_px_per_mm == hi
    assert Parameters(res_px_per_mm=lo).res_px_per_mm == lo
    assert Parameters(pitch_mm=PITCH_MM[1]).pitch_mm == PITCH_MM[1]
    # The dot the engine estimates for the finest pitch (0.08 pitch) is a valid dot too.
    fine = Parameters(pitch_mm=PITCH_MM[0], dot_mm=0.08 * PITCH_MM[0])
    assert fine.dot_mm >= DOT_MM[0]
    assert Parameters(res_px_per_mm=np.float32(22.0), pitch_mm=np.int64(1)).pitch_mm == 1


@pytest.mark.parametrize(
    ("flag", "value", "field"),
    [
        ("--res", "inf", "res_px_per_mm"),
        ("--res", "1e300", "res_px_per_mm"),
        ("--pitch-mm", "1e-300", "pitch_mm"),
        ("--dot-mm", "nan", "dot_mm"),
    ],
)
def test_analyze_refuses_a_bad_scale_before_writing(folder, tmp_path, capsys, flag, value, field):
    out = tmp_path / "out"
    argv = ["analyze", str(folder), "--out", str(out), "--quiet", flag, value]
    err = _cli_error(capsys, argv)
    assert f"{field} ({flag}) must be a number from" in err and not out.exists()


def test_verify_refuses_an_infinite_res(seq, folder, capsys):
    argv = ["verify", "--image", str(folder / "IMG_1.tif"), "--roi", _roi(seq.corners)]
    err = _cli_error(capsys, [*argv, "--frames", "2", "--res", "inf"])
    assert "res_px_per_mm (--res)" in err and "not inf" in err


# -- node and board counts are integers ------------------------------------------------


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--local-node", "inf,1"], "--local-node 'inf,1': give whole numbers >= 0"),
        (["--local-node", "nan,1"], "--local-node 'nan,1': give whole numbers >= 0"),
        (["--local-node", "1e3,1"], "--local-node '1e3,1': give whole numbers >= 0"),
        (["--local-node", "1,2,3"], "--local-node '1,2,3': give 2 or 4 comma-separated"),
        (["--fixed-plate", "0,0,50,50", "--plate-pattern", "inf,3"], "--plate-pattern 'inf,3'"),
        (["--fixed-plate", "0,0,50,50", "--plate-pattern", "nan,3"], "--plate-pattern 'nan,3'"),
    ],
)
def test_node_and_pattern_flags_must_be_integers(seq, folder, tmp_path, capsys, extra, message):
    log = tmp_path / "log.csv"
    log.write_text(LOG)
    out = tmp_path / "out"
    argv = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(out), "--quiet"]
    argv += ["--machine-log", str(log), "--frame-interval", "1", "--time-shift", "0", *extra]
    assert message in _cli_error(capsys, argv) and not out.exists()


# -- the ROI corners --------------------------------------------------------------------


def test_a_nan_roi_corner_is_refused_as_not_finite(seq, folder, tmp_path, capsys):
    corners = seq.corners.copy()
    corners[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"ROI corners must be finite numbers, not \(row nan"):
        order_corners(corners)
    with pytest.raises(ValueError, match=r"exactly 4 corner points .* shape \(3, 2\)"):
        order_corners(seq.corners[:3])
    roi = "nan," + _roi(seq.corners).split(",", 1)[1]
    argv = ["analyze", str(folder), "--roi", roi, "--out", str(tmp_path / "o"), "--quiet"]
    err = _cli_error(capsys, argv)
    assert "must be finite numbers" in err and "shape" not in err


# -- corrections: forced positions inside the frame, nodes inside the grid ---------------


@pytest.mark.parametrize(
    ("y", "x", "shown"),
    [(1e308, 1e308, "row 1e+308, col 1e+308"), (-1000.0, -1000.0, "row -1000, col -1000"),
     (np.nan, 60.0, "row nan, col 60"), (100.0, 360.0, "row 100, col 360")],
)  # fmt: skip
def test_a_forced_position_off_the_frame_is_refused(seq, y, x, shown):
    corrections = Corrections(forced=((2, 3, y, x),))
    with pytest.raises(ValueError) as info:
        setup_first_frame(seq.frames[0], seq.corners, _params(seq), corrections)
    message = str(info.value)
    assert message.startswith(f"forced node (grid_row 2, grid_col 3) at ({shown}) is not inside")
    assert "420 x 360 px (rows x cols) first frame" in message and "\n" not in message


@pytest.mark.parametrize("geometry", ["scale", "projective"])
@pytest.mark.parametrize(
    ("corrections", "node"),
    [
        (Corrections(deleted=((100, 100),)), "deleted node (grid_row 100, grid_col 100)"),
        (Corrections(deleted=((0, 12),)), "deleted node (grid_row 0, grid_col 12)"),
        (Corrections(forced=((15, 0, 60.0, 60.0),)), "forced node (grid_row 15, grid_col 0)"),
        (Corrections(deleted=((-1, 0),)), "deleted node (grid_row -1, grid_col 0)"),
    ],
)
def test_corrections_outside_the_grid_are_refused(seq, geometry, corrections, node):
    params = _params(seq, geometry=geometry)
    with pytest.raises(ValueError) as info:
        setup_first_frame(seq.frames[0], seq.corners, params, corrections)
    message = str(info.value)
    assert message.startswith(f"{node} is outside the grid of 15 x 12 nodes"), message
    assert "reset them" in message and "\n" not in message


def test_corrections_inside_the_grid_still_apply(seq):
    corrections = Corrections(deleted=((0, 0),), forced=((14, 11, *seq.corners[2]),))
    first = setup_first_frame(seq.frames[0], seq.corners, _params(seq), corrections)
    assert not first.assignment.valid[0, 0] and first.assignment.valid[14, 11]
    np.testing.assert_allclose(first.assignment.positions[14, 11], seq.corners[2], atol=0.5)


@pytest.mark.parametrize("geometry", ["scale", "projective"])
def test_a_forced_position_beyond_half_a_pitch_from_its_node_is_refused(seq, geometry):
    params = _params(seq, geometry=geometry)
    dot = setup_first_frame(seq.frames[0], seq.corners, params).assignment.positions[2, 3]
    pitch_px = seq.res_px_per_mm * params.pitch_mm
    # 0.3 pitch off, beside its dot: still that node's.
    near = Corrections(forced=((2, 3, dot[0], dot[1] + 0.3 * pitch_px),))
    kept = setup_first_frame(seq.frames[0], seq.corners, params, near).assignment
    assert kept.valid[2, 3] and np.hypot(*(kept.positions[2, 3] - dot)) <= 0.3 * pitch_px + 1e-9
    # Half-way to the next dot and beyond: the node would track another dot, or none.
    far = Corrections(forced=((2, 3, dot[0], dot[1] + 0.7 * pitch_px),))
    with pytest.raises(ValueError) as info:
        setup_first_frame(seq.frames[0], seq.corners, params, far)
    message = str(info.value)
    assert message.startswith("forced node (grid_row 2, grid_col 3) at (row "), message
    assert "more than half a pitch" in message and "\n" not in message


def test_every_node_deleted_is_a_one_line_error(seq):
    every = Corrections(deleted=tuple(np.ndindex(15, 12)))
    with pytest.raises(ValueError, match=r"^no grid node is left to track: every node was"):
        analyze(seq.frames, seq.corners, _params(seq), every)


def test_refinement_starting_off_the_image_does_not_index_it(seq):
    starts = np.array([[1e308, 1e308], [-1e308, 5.0], [np.nan, 5.0], seq.corners[0]])
    res = seq.res_px_per_mm
    pos, ok, _ = refine_subpixel(seq.frames[0], starts, 0.5 * seq.dot_mm * res, res)
    assert ok.tolist() == [False, False, False, True] and np.isnan(pos[:3]).all()


@pytest.fixture
def project(seq, folder, tmp_path):
    """Write a copy of a valid project with ``change(data)`` applied; return its path."""

    def make(change) -> str:
        path = tmp_path / "project.json"
        save_project(new_project(folder, seq.corners, _params(seq), None, path))
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))
        return str(path)

    return make


def _set(section: str, key: str, value):
    return lambda data: data[section].__setitem__(key, value)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_set("parameters", "res_px_per_mm", 1e300), "bad field parameters: invalid parameter: "
         "res_px_per_mm (--res) must be a number from 0.001 to 100000 px/mm, not 1e+300"),
        (_set("parameters", "pitch_mm", 1e-300), "pitch_mm (--pitch-mm) must be a number"),
        (_set("corrections", "forced", [[0, 0, 1e308, 1e308]]),
         "forced node (grid_row 0, grid_col 0) at (row 1e+308, col 1e+308) is not inside"),
        (_set("corrections", "forced", [[0, 0, -1000.0, -1000.0]]),
         "forced node (grid_row 0, grid_col 0) at (row -1000, col -1000) is not inside"),
        (_set("corrections", "forced", [[999, 999, 10.0, 10.0]]),
         "forced node (grid_row 999, grid_col 999) is outside the grid of 15 x 12 nodes"),
        (_set("corrections", "deleted", [[100, 100]]),
         "deleted node (grid_row 100, grid_col 100) is outside the grid of 15 x 12 nodes"),
        (_set("corrections", "deleted", [list(rc) for rc in np.ndindex(15, 12)]),
         "no grid node is left to track"),
    ],
)  # fmt: skip
def test_run_and_batch_refuse_a_bad_project(project, tmp_path, capsys, change, message):
    path = project(change)
    out = tmp_path / "results"
    assert message in _cli_error(capsys, ["run", path, "--quiet", "--out", str(out)])
    assert not out.exists()
    # batch's task on a worker: the same line, returned rather than raised.
    assert message in run_one(path, str(out))["error"]


# -- machine logs: what the command-line user can do ------------------------------------


def test_a_log_in_an_unknown_unit_says_what_to_do(tmp_path):
    # Short, long or metric ton: the file does not say, so nothing is guessed.
    path = tmp_path / "tonf.csv"
    path.write_text(LOG.replace("force [N]", "force [tonf]"))
    with pytest.raises(MachineError) as info:
        read_machine_log(path)
    message = str(info.value)
    assert message.startswith("tonf.csv: force column 'force' is in 'tonf', not one of N, kN")
    assert "command line cannot convert it" in message and "convert the column to N" in message
    assert "units={'force': ...}" in message  # the Python API's way stays named
    log = read_machine_log(path, units={"force": "kN"})
    assert log.force_n[2] == pytest.approx(3.0e3)


@pytest.mark.parametrize(
    ("unit", "newton"),
    [("lbf", 4.4482216152605), ("lb", 4.4482216152605), ("lbs", 4.4482216152605),
     ("kgf", 9.80665), ("kp", 9.80665), ("gf", 9.80665e-3), ("daN", 10.0)],
)  # fmt: skip
def test_force_units_of_us_and_older_machines_are_converted(tmp_path, unit, newton):
    path = tmp_path / "log.csv"
    path.write_text(LOG.replace("force [N]", f"force [{unit}]"))
    assert read_machine_log(path).force_n[2] == pytest.approx(3.0 * newton, rel=1e-12)


def test_a_log_without_known_columns_names_the_flag(tmp_path):
    path = tmp_path / "abc.csv"
    path.write_text("a,b,c\n0,1,2\n1,2,3\n")
    with pytest.raises(MachineError) as info:
        read_machine_log(path)
    message = str(info.value)
    assert message.startswith("abc.csv: no time column (columns: a, b, c)")
    assert "--log-columns TIME,FORCE,CROSSHEAD" in message and "rig.log_columns" in message
    assert "Python: time=..." in message and "\n" not in message
    assert read_machine_log(path, columns={"time": "a", "force": "b", "crosshead": 2})


def test_analyze_reports_an_unusable_log_in_one_line(seq, folder, tmp_path, capsys):
    log = tmp_path / "tonf.csv"
    log.write_text(LOG.replace("force [N]", "force [tonf]"))
    out = tmp_path / "out"
    argv = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(out), "--quiet"]
    argv += ["--machine-log", str(log), "--frame-interval", "1", "--time-shift", "0"]
    err = _cli_error(capsys, argv)
    assert "tonf.csv: force column 'force' is in 'tonf'" in err and "convert the column" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--width-mm", "0", "'0': give a number above 0"),
        ("--thickness-mm", "nan", "'nan': give a number above 0"),
        ("--clamp-length-mm", "-7", "'-7': give a number above 0"),
        ("--plate-square-mm", "inf", "'inf': give a number above 0"),
        ("--time-shift", "nan", "'nan': give a number of seconds"),
        ("--raw-route", "bayer2x2", "invalid choice: 'bayer2x2'"),
    ],
)
def test_a_malformed_flag_is_one_line_before_anything_runs(flag, value, message, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["analyze", "no-such-folder", "--out", "o", flag, value])
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1  # not argparse's usage block
    assert lines[0].startswith(f"paperstrain analyze: error: argument {flag}: {message}")
    assert lines[0].endswith("; see paperstrain analyze --help")


@pytest.mark.parametrize(
    ("deleted", "forced", "both"),
    [
        (((1, 2), (1, 2)), (), "deleted twice"),
        (((1, 2),), ((1, 2, 30.0, 40.0),), "deleted and forced"),
        ((), ((1, 2, 30.0, 40.0), (1, 2, 31.0, 41.0)), "forced twice"),
    ],
)
def test_a_node_corrected_twice_is_refused(deleted, forced, both):
    with pytest.raises(ValueError) as excinfo:
        Corrections(deleted, forced)
    assert str(excinfo.value) == (
        f"node (grid_row 1, grid_col 2) is {both} in the corrections; keep one correction per node"
    )
