"""Project files: save, load, validate, rerun headless (``paperstrain run``)."""

from __future__ import annotations

import copy
import csv
import errno
import hashlib
import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _frames import write_tiffs
from _fuzz import damage_at, json_values, load_or_project_error, locations
from _results import assert_same_results
from napari_paperstrain.cli import main
from napari_paperstrain.engine import Parameters, analyze, synth
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import open_sequence
from napari_paperstrain.project import (
    FrameChangedWarning,
    Project,
    ProjectError,
    load_project,
    load_results,
    new_project,
    results_current,
    results_dir,
    run_project,
    save_project,
    save_results,
)
from napari_paperstrain.workflow import RunResult, write_run

PARAMS = Parameters(dot_mm=0.25, base_m=2, min_strain_fraction=0.25)
CORRECTIONS = Corrections(deleted=((3, 4),))
RESULT_FILES = ("markers.csv", "strain.csv", "summary.json", "fields.npz")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """Five generated frames as 16-bit TIFFs, as a camera would store them."""
    seq = synth.demo_sequence(n_frames=5)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _make(sequence, where: Path, name: str = "test.json") -> Path:
    """A saved project in ``where`` with its frames below it in ``where/frames``."""
    seq, frames = sequence
    shutil.copytree(frames, where / "frames")
    project = new_project(where / "frames", seq.corners, PARAMS, CORRECTIONS, where / name)
    return save_project(project).path


def _one_line_error(excinfo) -> str:
    message = str(excinfo.value)
    assert len(message.splitlines()) == 1
    return message


def test_new_save_load_round_trip(sequence, tmp_path):
    seq, frames = sequence
    shutil.copytree(frames, tmp_path / "frames")
    path = tmp_path / "test.json"
    machine = {"path": "machine/test1.csv", "columns": {"force": "Kraft [N]"}}
    project = new_project(tmp_path / "frames", seq.corners, PARAMS, CORRECTIONS, path)
    project = project.updated(notes="sample 1, MD", machine=machine)
    assert project.path == path and not path.exists()
    saved_project = save_project(project)
    loaded = load_project(path)
    assert loaded == saved_project and loaded.path == path
    assert loaded.machine == machine and loaded.notes == "sample 1, MD"
    saved = json.loads(path.read_text())
    assert saved["schema_version"] == 1 and saved["corrections"]["deleted"] == [[3, 4]]
    assert [f["path"] for f in saved["frames"]] == [f"frames/IMG_{i}.tif" for i in range(1, 6)]
    frame0 = tmp_path / "frames" / "IMG_1.tif"
    assert saved["frames"][0]["sha256"] == hashlib.sha256(frame0.read_bytes()).hexdigest()
    assert saved["frames"][0]["size"] == frame0.stat().st_size
    assert set(saved["parameters"]) == set(PARAMS.to_dict())
    assert loaded.parameters() == PARAMS and loaded.corrections() == CORRECTIONS
    np.testing.assert_array_equal(np.array(loaded.roi_corners), seq.corners)
    assert loaded.frame_paths() == [tmp_path / "frames" / f"IMG_{i}.tif" for i in range(1, 6)]
    changed = loaded.updated(notes="jaw slipped at frame 3", corrections=Corrections())
    again = load_project(save_project(changed).path)
    assert again.notes == "jaw slipped at frame 3" and again.corrections() == Corrections()
    assert again.created == loaded.created and again.modified >= loaded.modified


def test_frames_outside_the_folder_are_stored_absolute(sequence, tmp_path):
    seq, frames = sequence
    project = new_project(frames, seq.corners, PARAMS, None, tmp_path / "p.json")
    saved = json.loads(save_project(project).path.read_text())
    assert saved["frames"][0]["path"] == (frames / "IMG_1.tif").as_posix()
    assert load_project(tmp_path / "p.json").frame_paths()[0] == frames / "IMG_1.tif"


def test_run_gives_the_results_of_analyze(sequence, tmp_path, capsys):
    path = _make(sequence, tmp_path)
    assert main(["run", str(path), "--quiet"]) == 0
    out = results_dir(path)
    assert out == tmp_path / "test.results" and "results in" in capsys.readouterr().out
    frames = open_sequence(tmp_path / "frames")
    a = analyze(frames, sequence[0].corners, PARAMS, CORRECTIONS)
    with open(out / "strain.csv") as f:
        rows = list(csv.DictReader(f))
    np.testing.assert_array_equal([float(r["mean_strain_y"]) for r in rows], a.strain.mean_y)
    with np.load(out / "fields.npz") as fields:
        np.testing.assert_array_equal(fields["eps_y"], a.strain.eps_y)
        assert not fields["valid"][:, 3, 4].any()  # the deleted node stays deleted
    direct = tmp_path / "direct"
    write_run(direct, RunResult(a), [p.name for p in frames.paths])
    assert_same_results(out, direct)
    assert results_current(path)
    assert json.loads((out / "done.json").read_text())["frames"] == 5


def test_a_moved_project_folder_runs_the_same(sequence, tmp_path):
    path = _make(sequence, tmp_path / "lab")
    run_project(path)
    moved = Path(shutil.move(tmp_path / "lab", tmp_path / "elsewhere" / "lab2"))
    # Moved with the project: still current; rerun anyway into a new folder to compare.
    assert results_current(moved / "test.json")
    run_project(moved / "test.json", moved / "rerun")
    assert_same_results(moved / "test.results", moved / "rerun")


def test_results_read_back_give_the_same_analysis(sequence, tmp_path):
    path = _make(sequence, tmp_path)
    assert load_results(load_project(path)) is None  # no results yet
    ran = run_project(path)
    back = load_results(load_project(path))
    np.testing.assert_array_equal(back.positions, ran.positions)
    np.testing.assert_array_equal(back.strain.eps_y, ran.strain.eps_y)
    assert back.fit.intercept == ran.fit.intercept and back.corrections == CORRECTIONS
    write_run(tmp_path / "again", RunResult(back), [f"IMG_{i}.tif" for i in range(1, 6)])
    assert_same_results(tmp_path / "again", results_dir(path))
    save_project(load_project(path).updated(params=Parameters(dot_mm=0.25, base_m=3)))
    assert load_results(load_project(path)) is None  # of other parameters: not current
    unsaved = Project.model_validate(load_project(path).model_dump())  # no file
    with pytest.raises(ProjectError, match="save the project before its results"):
        save_results(unsaved, back)


def test_results_current_follows_the_analysis_inputs(sequence, tmp_path):
    path = _make(sequence, tmp_path)
    run_project(path)
    project = load_project(path)
    save_project(project.updated(notes="notes do not change the results"))
    assert results_current(path)
    save_project(project.updated(params=Parameters(dot_mm=0.25, base_m=3)))
    assert not results_current(path)


@pytest.mark.parametrize("failing", ["replace", "fsync"])
def test_a_failed_save_keeps_the_previous_file(sequence, tmp_path, monkeypatch, failing):
    path = _make(sequence, tmp_path)
    before = sorted(os.listdir(tmp_path))
    old = load_project(path)

    def disk_full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, failing, disk_full)
    with pytest.raises(OSError, match="No space"):
        save_project(old.updated(notes="never written"))
    monkeypatch.undo()
    assert load_project(path) == old
    assert sorted(os.listdir(tmp_path)) == before  # no temporary file left


def test_a_failed_rerun_keeps_the_previous_results(sequence, tmp_path, monkeypatch):
    path = _make(sequence, tmp_path)
    run_project(path)
    before = {n: (results_dir(path) / n).read_bytes() for n in RESULT_FILES}
    listing = sorted(os.listdir(tmp_path))

    def disk_full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "rename", disk_full)
    with pytest.raises(OSError):
        run_project(path)
    monkeypatch.undo()
    assert {n: (results_dir(path) / n).read_bytes() for n in RESULT_FILES} == before
    assert sorted(os.listdir(tmp_path)) == listing


def test_run_never_deletes_a_folder_of_other_files(sequence, tmp_path):
    path = _make(sequence, tmp_path)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.docx").write_text("precious")
    with pytest.raises(ValueError, match="holds other files"):
        run_project(path, tmp_path / "mine")
    assert (tmp_path / "mine" / "thesis.docx").read_text() == "precious"


def _edit(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (lambda p: p.write_text('{"schema_version": 1,\n  "frames": [}'), "line 2, column"),
        (lambda p: p.write_text("[1, 2]"), "not a project object"),
        (lambda p: p.unlink(), "not found; check the path"),
        (
            lambda p: _edit(p, lambda d: d.update(schema_version=3)),
            "newer napari-paperstrain (schema 3, this version reads up to 1); upgrade",
        ),
        (
            lambda p: _edit(p, lambda d: d["parameters"].update(base_m="2")),
            "bad field parameters.base_m: Input should be a valid integer",
        ),
        (lambda p: _edit(p, lambda d: d["frames"][1].update(size=-1)), "frames[1].size"),
        (lambda p: _edit(p, lambda d: d["roi_corners"].pop()), "roi_corners"),
        (lambda p: _edit(p, lambda d: d["parameters"].update(base_m=0)), "base m must be"),
        (lambda p: _edit(p, lambda d: d.pop("frames")), "frames: Field required"),
        (lambda p: _edit(p, lambda d: d.update(notse="typo")), "notse: Extra inputs"),
        (
            lambda p: (p.parent / "frames" / "IMG_4.tif").unlink(),
            "frame IMG_4.tif listed in test.json not found",
        ),
    ],
)
def test_bad_projects_give_one_line_errors(sequence, tmp_path, capsys, corrupt, message):
    path = _make(sequence, tmp_path)
    corrupt(path)
    with pytest.raises(ProjectError) as excinfo:
        load_project(path)
    assert message in _one_line_error(excinfo)
    assert main(["run", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_a_changed_frame_gives_a_warning(sequence, tmp_path):
    path = _make(sequence, tmp_path)
    frame = tmp_path / "frames" / "IMG_2.tif"
    os.utime(frame, (1e9, 1e9))  # touched, same content: not a change
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_project(path)
    data = bytearray(frame.read_bytes())
    data[-1] ^= 1  # same size, other content
    frame.write_bytes(bytes(data))
    with pytest.warns(FrameChangedWarning, match="IMG_2.tif .* changed .*SHA-256") as record:
        load_project(path)
    assert len(record) == 1 and len(str(record[0].message).splitlines()) == 1
    assert not results_current(path)


def test_swapped_frames_of_one_size_and_mtime_are_a_change(sequence, tmp_path):
    # Frames from an SD card or a zip: one 2-s mtime for the lot, and (uncompressed, one
    # sensor) one size. Swapping two after a run keeps both; only their content tells.
    seq, folder = sequence
    shutil.copytree(folder, tmp_path / "frames")
    frames = [tmp_path / "frames" / f"IMG_{k}.tif" for k in range(1, 6)]
    assert len({f.stat().st_size for f in frames}) == 1
    for f in frames:
        os.utime(f, ns=(1_700_000_000_000_000_000,) * 2)
    project = new_project(tmp_path / "frames", seq.corners, PARAMS, None, tmp_path / "t.json")
    path = save_project(project).path
    run_project(path)
    assert results_current(path)
    a, b = frames[1], frames[2]
    a.rename(tmp_path / "swap")
    b.rename(a)
    (tmp_path / "swap").rename(b)
    assert [(f.stat().st_size, f.stat().st_mtime_ns) for f in (a, b)] == [
        (frames[0].stat().st_size, 1_700_000_000_000_000_000)
    ] * 2
    assert not results_current(path)
    with pytest.warns(FrameChangedWarning) as record:
        load_project(path)
    assert sorted(str(w.message).split()[1] for w in record) == ["IMG_2.tif", "IMG_3.tif"]
    # Swapped back, and a frame rewritten in place with its mtime set back: the same.
    a.rename(tmp_path / "swap")
    b.rename(a)
    (tmp_path / "swap").rename(b)
    assert results_current(path)
    data = bytearray(a.read_bytes())
    data[-1] ^= 1
    a.write_bytes(bytes(data))
    os.utime(a, ns=(1_700_000_000_000_000_000,) * 2)
    assert not results_current(path)


def test_run_names_a_changed_frame_on_stderr_and_runs(sequence, tmp_path, capsys):
    path = _make(sequence, tmp_path)
    frame = tmp_path / "frames" / "IMG_2.tif"
    data = bytearray(frame.read_bytes())
    data[-1] ^= 1  # same size, other content (the user re-exported it, say)
    frame.write_bytes(bytes(data))
    assert main(["run", str(path), "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    # One line names the frame (the demo paper's fibres get a line of their own).
    (line,) = [x for x in err if "IMG_2.tif" in x]
    assert line.startswith("paperstrain run: warning: ") and "changed" in line
    assert all(x.startswith("paperstrain run: warning: ") for x in err)
    # The project still records the old frame: until it is saved again its results are
    # not current, so batch reruns it and warns again rather than trusting either.
    assert not results_current(path)


# --- The loader against anything: it loads a valid Project or raises ProjectError. ---

JSON = json_values(max_list=4, max_leaves=12)
KEYS = st.sampled_from(
    "schema_version frames path size mtime sha256 roi_corners parameters base_m dot_mm "
    "corrections forced deleted notes machine created modified".split()
) | st.text(max_size=8)


@st.composite
def corrupted(draw, valid: dict):
    """``valid`` with a few values replaced, keys deleted or added, anywhere in it."""
    doc = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 3))):
        # Not the whole document: test_loader_on_arbitrary_bytes covers that.
        where = draw(st.sampled_from(list(locations(doc))[1:] or [("schema_version",)]))
        damage_at(draw, doc, where, valid, JSON, KEYS)
    return doc


@pytest.fixture(scope="module")
def valid_project(sequence, tmp_path_factory):
    return _make(sequence, tmp_path_factory.mktemp("fuzz"))


def _load_or_project_error(path: Path) -> None:
    project = load_or_project_error(path)
    if project is not None:
        project.parameters(), project.corrections(), project.frame_paths()
        project.analysis_key()


_FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_FUZZ
@given(data=st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_loader_on_arbitrary_bytes(valid_project, data):
    target = valid_project.with_name("fuzz_bytes.json")
    target.write_bytes(data)
    _load_or_project_error(target)


@_FUZZ
@given(data=st.data())
def test_loader_on_corrupted_projects(valid_project, data):
    doc = data.draw(corrupted(json.loads(valid_project.read_text())))
    target = valid_project.with_name("fuzz_doc.json")
    target.write_text(json.dumps(doc))
    _load_or_project_error(target)
