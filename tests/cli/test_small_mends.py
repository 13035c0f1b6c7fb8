"""Small bad inputs, each one line naming what to do: negative and empty ROI values, a
threshold that is not a number, project files with huge integers or a BOM, verify's --out,
and run's frame warnings when it fails."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import napari_paperstrain.cli._main as cli
from _frames import write_tiffs
from napari_paperstrain.engine import Parameters, synth
from napari_paperstrain.project import ProjectError, load_project, new_project, save_project


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=3)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_a_negative_roi_value_is_read_as_a_value(frames, tmp_path, capsys):
    _, folder = frames
    roi = "-50,0,-50,300,400,300,400,0"
    out = ["--out", str(tmp_path / "o"), "--quiet"]
    code = cli.main(["analyze", str(folder), "--roi", roi, *out])
    # Not argparse's "expected one argument": the corner is named as outside the image.
    assert code == 2
    assert "ROI corner (row -50.0, col 0.0) is outside" in _err(capsys)


def test_an_empty_roi_is_refused_not_automatic(frames, tmp_path, capsys):
    _, folder = frames
    assert cli.main(["analyze", str(folder), "--roi=", "--out", str(tmp_path / "o")]) == 2
    assert "--roi needs 8 values" in _err(capsys)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e308"])
def test_a_threshold_that_is_not_a_finite_number_is_one_line(frames, tmp_path, capsys, value):
    _, folder = frames
    with pytest.raises(SystemExit) as exc:
        cli.main(["analyze", str(folder), "--threshold", value, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = _err(capsys)
    assert f"argument --threshold: '{value}': give a finite number" in err
    assert "lower the threshold" not in err


def test_verify_out_that_cannot_be_written_is_refused_first(tmp_path, capsys, monkeypatch):
    import napari_paperstrain.engine.synth._verify as verify

    afile = tmp_path / "afile"
    afile.write_text("mine")
    calls = []
    monkeypatch.setattr(verify, "table1", lambda **k: calls.append(k) or [])
    assert cli.main(["verify", "--out", str(afile)]) == 2
    assert "--out" in _err(capsys) and calls == []
    assert afile.read_text() == "mine"


def _project(frames, where):
    seq, folder = frames
    shutil.copytree(folder, where / "frames")
    params = Parameters(dot_mm=0.25)
    return save_project(new_project(where / "frames", seq.corners, params, None, where / "p.json"))


def test_a_project_with_a_bom_loads_and_a_huge_integer_names_the_file(frames, tmp_path):
    path = _project(frames, tmp_path).path
    text = path.read_bytes()
    path.write_bytes(b"\xef\xbb\xbf" + text)  # saved by an editor that writes a BOM
    assert load_project(path).frames
    path.write_bytes(text.replace(b'"base_m": 2', b'"base_m": ' + b"9" * 5000))
    with pytest.raises(ProjectError) as exc:
        load_project(path)
    message = str(exc.value)
    assert len(message.splitlines()) == 1 and str(path) in message


def test_run_names_the_changed_frames_even_when_it_fails(frames, tmp_path, capsys):
    path = _project(frames, tmp_path).path
    frame = tmp_path / "frames" / "IMG_3.tif"
    frame.write_bytes(b"\0" * frame.stat().st_size)  # wiped in place: changed, unreadable
    assert cli.main(["run", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert any("warning: frame IMG_3.tif" in x and "changed" in x for x in err), err
    assert err[-1].startswith("paperstrain run: error: IMG_3.tif")


def test_machine_logs_empty_column_utf16_and_a_sync_without_overlap(tmp_path):
    from napari_paperstrain.engine import MachineError, SyncError
    from napari_paperstrain.engine.io import read_machine_log
    from napari_paperstrain.engine.rig import find_time_shift

    text = "Time [s],Force [N],Crosshead [mm]\n" + "".join(
        f"{i * 0.5},{i * 1.5},{i * 0.1:.1f}\n" for i in range(20)
    )
    (tmp_path / "utf8.csv").write_text(text, encoding="utf-8")
    (tmp_path / "utf16.csv").write_text(text, encoding="utf-16")  # Excel's "Unicode text"
    a, b = (read_machine_log(tmp_path / n) for n in ("utf8.csv", "utf16.csv"))
    np.testing.assert_array_equal(a.crosshead_mm, b.crosshead_mm)
    empty = "".join(
        line.rsplit(",", 1)[0] + ",\n" if i else line + "\n"
        for i, line in enumerate(text.splitlines())
    )
    (tmp_path / "empty.csv").write_text(empty, encoding="utf-8")
    with pytest.raises(MachineError, match=r"empty\.csv: crosshead column .* holds no numbers"):
        read_machine_log(tmp_path / "empty.csv")
    t = np.arange(10.0)
    with pytest.raises(SyncError) as exc:
        find_time_shift(t, t, t + 1e6, t, dt_range=(-5.0, 5.0))
    assert "dt_range" not in str(exc.value) and "--time-shift" in str(exc.value)


def test_a_proposed_roi_off_the_dots_asks_for_roi_not_for_a_click(tmp_path, capsys):
    # A 5 px pitch: the grid is found, but its corners are not on the dots the detection
    # keeps (measured: bottom-right corner 5.0 px from the nearest dot, at pitch 5.0 px).
    spec = synth.PaperSpec(shape=(200, 200), res_px_per_mm=5.0, n_rows=20, n_cols=20,
                           dot_mm=0.3, texture=0.01, seed=1)  # fmt: skip
    seq = synth.make_sequence(spec, synth.motion_series("tensile", 2, 0.01), poisson=0.25)
    folder = write_tiffs(seq.frames, tmp_path / "frames")
    assert cli.main(["analyze", str(folder), "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert "no --roi given, and the ROI proposed from the grid" in err
    assert "click the centre" not in err and err.endswith("give --roi Y0,X0,Y1,X1,Y2,X2,Y3,X3")


@pytest.mark.parametrize("export", ["example2_instron8852_dataLogger.csv", "am1.csv"])
def test_a_ragged_row_in_a_real_export_is_named(shared_data, tmp_path, export):
    # A row cut short halfway down (a copy interrupted, an edit): it split the table, and
    # gave "no time column" (am1.csv) or silently half the rows (356 of 712, Instron).
    from napari_paperstrain.engine import MachineError
    from napari_paperstrain.engine.io import read_machine_log

    (path,) = (shared_data / "testing_machine").rglob(export)
    lines = path.read_bytes().splitlines(keepends=True)
    i = len(lines) // 2
    sep = next(d for d in (b";", b"\t", b",") if d in lines[i])  # the file's delimiter
    lines[i] = lines[i].rsplit(sep, 1)[0] + b"\n"
    damaged = tmp_path / export
    damaged.write_bytes(b"".join(lines))
    with pytest.raises(MachineError, match=rf"{export}: line {i + 1} breaks the table"):
        read_machine_log(damaged)


@pytest.mark.parametrize("value", ["1e308", "-1e10"])
def test_a_time_shift_beyond_any_clock_is_one_line(frames, tmp_path, capsys, value):
    _, folder = frames
    args = ["analyze", str(folder), "--out", str(tmp_path / "o"), "--time-shift", value]
    with pytest.raises(SystemExit) as exc:
        cli.main([*args, "--frame-interval", "1"])
    assert exc.value.code == 2
    err = _err(capsys)
    assert f"argument --time-shift: '{value}': give a number of seconds, up to 1e9" in err
    assert len(err) < 200  # not 300 digits
