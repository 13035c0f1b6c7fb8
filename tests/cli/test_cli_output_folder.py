"""``paperstrain analyze --out``: written as a whole, checked before the tracking.

The results folder is written into a temporary folder beside it and renamed into place,
as ``run`` does, so a second analysis with other options leaves none of the first one's
files behind, and a folder holding anything but result files (the user's notes, the
frames) is refused, before any frame is tracked.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import napari_paperstrain.cli._main as cli
from _frames import write_tiffs
from napari_paperstrain.engine import synth
from napari_paperstrain.workflow import replace_dir


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=3)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _args(frames, out) -> list[str]:
    seq, folder = frames
    roi = ",".join(f"{v:.2f}" for v in np.asarray(seq.corners).ravel())
    return ["analyze", str(folder), "--roi", roi, "--out", str(out), "--quiet"]


def _tracked(monkeypatch) -> list[int]:
    """Count the frames the CLI tracks, to show a refusal came before the tracking."""
    calls: list[int] = []
    real = cli.run_with_progress

    def counting(frames, *args, **kwargs):
        calls.append(len(frames))
        return real(frames, *args, **kwargs)

    monkeypatch.setattr(cli, "run_with_progress", counting)
    return calls


def test_a_second_analysis_leaves_no_file_of_the_first(rig_lab, tmp_path, monkeypatch):
    seq, lab = rig_lab
    out = tmp_path / "out"
    roi = ",".join(f"{v:.2f}" for v in seq.corners.ravel())
    base = ["analyze", str(lab / "frames"), "--roi", roi, "--out", str(out), "--quiet"]
    base += ["--res", str(seq.spec.res_px_per_mm), "--dot-mm", str(seq.spec.dot_mm)]
    box = [",".join(f"{v:.1f}" for v in r) for r in (seq.fixed_region, seq.moving_region)]
    rig = ["--fixed-plate", box[0], "--moving-plate", box[1], "--plate-pattern", "3,7"]
    rig += ["--machine-log", str(lab / "machine.csv"), "--frame-interval", "1"]
    import napari_paperstrain.workflow._rig as _rig_options

    reads = []
    real = _rig_options.read_machine_log
    monkeypatch.setattr(
        _rig_options, "read_machine_log", lambda *a, **k: reads.append(a) or real(*a, **k)
    )
    assert cli.main([*base, *rig]) == 0
    assert len(reads) == 1  # checked before the tracking, and that read is the one used
    assert (out / "tensile.json").exists() and (out / "force_strain.png").exists()
    assert cli.main(base) == 0  # without the plates and the log: their files must go
    names = sorted(p.name for p in out.iterdir())
    assert names == [".paperstrain", "fields.npz", "markers.csv", "strain.csv", "summary.json"]
    assert "quality" in json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("kind", ["notes", "frames"])
def test_a_folder_holding_other_files_is_refused_before_tracking(
    frames, tmp_path, capsys, monkeypatch, kind
):
    _, folder = frames
    if kind == "notes":
        out = tmp_path / "mine"
        out.mkdir()
        (out / "notes.txt").write_text("sample 3, 23 C, 50 % RH")
        (out / "summary.json").write_text("{}")  # a file of the user's, of a result's name
        other = "notes.txt"
    else:
        out, other = folder, "IMG_"  # the frames' own folder
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    tracked = _tracked(monkeypatch)
    assert cli.main(_args(frames, out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"paperstrain analyze: error: --out: results folder {out} holds")
    assert other in err and err.endswith("choose another output folder")
    assert tracked == []
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_folder_of_the_users_own_result_named_files_is_refused(
    frames, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "summary.json").write_text('{"sample": 3}')  # the user's own files, by our names
    (out / "strain.csv").write_text("0.1,0.2\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    tracked = _tracked(monkeypatch)
    assert cli.main(_args(frames, out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and tracked == []
    assert err.startswith(f"paperstrain analyze: error: --out: results folder {out} was not")
    assert "no .paperstrain file" in err and "strain.csv, summary.json" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    with pytest.raises(ValueError, match="was not written by paperstrain"):
        replace_dir(out, lambda folder: (folder / "summary.json").write_text("{}"))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_results_folders_of_ours_are_replaced_with_or_without_the_marker(frames, tmp_path):
    out = tmp_path / "out"
    assert cli.main(_args(frames, out)) == 0
    marker = json.loads((out / ".paperstrain").read_text())
    assert marker["written_by"] == "napari-paperstrain"
    # Written before the marker: the whole standard set, or a done.json of ours.
    (out / ".paperstrain").unlink()
    replace_dir(out, lambda folder: (folder / "summary.json").write_text("{}"))
    assert sorted(p.name for p in out.iterdir()) == [".paperstrain", "summary.json"]
    (out / ".paperstrain").unlink()
    (out / "done.json").write_text(json.dumps({"files": {"summary.json": 2}}))
    replace_dir(out, lambda folder: (folder / "strain.csv").write_text(""))
    assert sorted(p.name for p in out.iterdir()) == [".paperstrain", "strain.csv"]


@pytest.mark.parametrize("where", ["file", "below a file"])
def test_an_output_path_that_cannot_be_a_folder_is_refused_before_tracking(
    frames, tmp_path, capsys, monkeypatch, where
):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    out = afile if where == "file" else afile / "results"
    tracked = _tracked(monkeypatch)
    assert cli.main(_args(frames, out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and tracked == []
    expected = "exists and is not a folder" if where == "file" else f"{afile} is a file"
    assert expected in err
    assert afile.read_text() == "not a folder"


def test_a_read_only_results_folder_is_refused_and_left_as_it_is(
    frames, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "kept"
    assert cli.main(_args(frames, out)) == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    os.chmod(out, 0o555)  # the user protects these results
    try:
        tracked = _tracked(monkeypatch)
        assert cli.main(_args(frames, out)) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and tracked == []
        assert err.startswith(f"paperstrain analyze: error: --out: results folder {out} is ")
        assert "read-only; make it writable (chmod u+w)" in err
        # The library call run and batch go through refuses it too, and writes nothing.
        with pytest.raises(ValueError, match="is read-only"):
            replace_dir(out, lambda folder: (folder / "summary.json").write_text("{}"))
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]  # no .old, no .tmp
    finally:
        os.chmod(out, 0o755)


def test_frames_with_names_that_are_not_utf8_are_written_back_byte_for_byte(frames, tmp_path):
    seq, folder = frames
    latin = tmp_path / "latin"
    latin.mkdir()
    for i, src in enumerate(sorted(folder.iterdir())):
        # An old card or a Windows share: "IMG_é_1.tif" in Latin-1 bytes.
        name = os.fsdecode(b"IMG_\xe9_%d.tif" % (i + 1))
        (latin / name).write_bytes(src.read_bytes())
    out = tmp_path / "out"
    assert cli.main(_args((seq, latin), out)) == 0
    markers = (out / "markers.csv").read_bytes()
    assert b",IMG_\xe9_1.tif," in markers


def test_one_project_reached_through_a_symlink_is_run_once(tmp_path):
    from napari_paperstrain.cli import batch_targets

    (tmp_path / "proj").mkdir()
    (tmp_path / "proj" / "p.json").write_text("{}")
    (tmp_path / "link").symlink_to(tmp_path / "proj")
    given = [str(tmp_path / "proj" / "p.json"), str(tmp_path / "link" / "p.json")]
    assert list(batch_targets(given, None)) == [tmp_path / "proj" / "p.json"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--machine-log", "absent.csv"], "absent.csv: cannot read"),
        (["--frame-interval", "0"], "frame interval 0.0 s is not positive"),
    ],
)
def test_a_bad_machine_log_or_interval_is_refused_before_tracking(
    frames, tmp_path, capsys, monkeypatch, extra, message
):
    tracked = _tracked(monkeypatch)
    args = [*_args(frames, tmp_path / "o"), "--time-shift", "0", *extra]
    if "--machine-log" not in extra:
        args += ["--machine-log", str(tmp_path / "log.csv")]
        (tmp_path / "log.csv").write_text("Time [s],Force [N],Crosshead [mm]\n0,0,0\n1,1,1\n")
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert tracked == [] and not (tmp_path / "o").exists()


def test_an_unreadable_first_frame_without_roi_names_the_file_not_the_roi(tmp_path, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "IMG_1.tif").write_text("not an image")
    (folder / "IMG_2.tif").write_text("not an image")
    assert cli.main(["analyze", str(folder), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("paperstrain analyze: error: IMG_1.tif: not a readable image")
    assert "--roi" not in err


@pytest.mark.parametrize("value", ["0", "1", "-3", "six"])
def test_verify_needs_two_frames_or_more(value, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["verify", "--frames", value])
    assert stop.value.code == 2
    assert "give a whole number of frames, 2 or more" in capsys.readouterr().err


def test_result_files_get_the_mode_of_any_new_file(frames, tmp_path):
    out = tmp_path / "out"
    old = os.umask(0o022)
    try:
        assert cli.main(_args(frames, out)) == 0
    finally:
        os.umask(old)
    modes = {p.name: p.stat().st_mode & 0o777 for p in out.iterdir()}
    assert set(modes.values()) == {0o644}, modes  # readable by the lab, as the frames are
    assert out.stat().st_mode & 0o777 == 0o755


def test_a_res_that_disagrees_with_the_grid_is_a_warning(frames, tmp_path, capsys):
    seq, _ = frames
    for res, warned in ((seq.res_px_per_mm, False), (2 * seq.res_px_per_mm, True)):
        out = tmp_path / f"res{res:g}"
        assert cli.main([*_args(frames, out), "--res", f"{res:g}"]) == 0
        lines = [x for x in capsys.readouterr().err.splitlines() if "RES given" in x]
        assert len(lines) == warned
        quality = json.loads((out / "summary.json").read_text())["quality"]
        assert any("RES given" in w for w in quality["warnings"]) == warned
    assert lines[0].startswith("paperstrain analyze: warning: the RES given, 44 px/mm, is 2.00")


def test_a_frame_list_gives_the_frames_order(frames, tmp_path, capsys):
    import csv

    _, folder = frames
    order = tmp_path / "order.txt"
    order.write_text("".join(f"{folder}/IMG_{n}.tif\n" for n in (1, 3, 2)), encoding="utf-8")
    args = _args(frames, tmp_path / "out")
    args.remove(str(folder))
    assert cli.main([*args, "--frame-list", str(order)]) == 0
    with open(tmp_path / "out" / "strain.csv", newline="") as f:
        files = [row["file"] for row in csv.DictReader(f)]
    assert files == ["IMG_1.tif", "IMG_3.tif", "IMG_2.tif"]
    # The frames and a list at once, or neither: one line, nothing tracked.
    capsys.readouterr()
    assert cli.main([*_args(frames, tmp_path / "o2"), "--frame-list", str(order)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert cli.main(["analyze", "--out", str(tmp_path / "o3")]) == 2
    assert "--frame-list FILE" in capsys.readouterr().err


def test_an_immutable_file_in_a_results_folder_is_refused_and_nothing_left_behind(
    frames, tmp_path, capsys
):
    import shutil
    import subprocess

    if shutil.which("chattr") is None or os.getuid() != 0:
        pytest.skip("chattr +i needs root and e2fsprogs")
    out = tmp_path / "kept"
    assert cli.main([*_args(frames, out)]) == 0
    capsys.readouterr()
    locked = out / "summary.json"
    if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode:
        pytest.skip("this file system has no immutable flag")
    try:
        assert cli.main(_args(frames, out)) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert "holds summary.json, which cannot be removed (immutable" in err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]  # no hidden .old
    finally:  # wherever the locked file went, so that the test folder can be removed
        subprocess.run(["chattr", "-R", "-i", str(tmp_path)], capture_output=True)
