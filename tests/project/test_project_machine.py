"""Projects with reference plates and a machine log: ``run`` and ``batch`` as ``analyze``.

A generated test (held two frames, then 1 % strain) between two plates, seen by a camera
that drifts and turns, with a plain-CSV machine log whose clock runs 1.37 s ahead of the
images; the frames and the log are in the project's folder.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _fuzz import damage_at, json_values, load_or_project_error, locations
from _rig_lab import DT, INTERVAL
from napari_paperstrain.cli import build_parser, main
from napari_paperstrain.cli import rig_options as options_of_flags
from napari_paperstrain.engine import Parameters
from napari_paperstrain.engine.io import STRAIN_COLUMNS
from napari_paperstrain.project import (
    FrameChangedWarning,
    ProjectError,
    load_project,
    new_project,
    results_current,
    results_dir,
    rig_options,
    rig_record,
    run_project,
    save_project,
    save_results,
)

STANDARD = ("markers.csv", "strain.csv", "summary.json", "fields.npz", "done.json")
MACHINE = ("plates.npz", "sync.json", "tensile.json", "sync.png", "force_strain.png",
           "local_strain_force.csv")  # fmt: skip


def _flags(seq, folder: Path) -> list[str]:
    box = ",".join(f"{v:.1f}" for v in seq.fixed_region)
    vertices = np.array(seq.moving_region)[[0, 1, 0, 3, 2, 3, 2, 1]]  # 8 values: 4 vertices
    return [
        "--fixed-plate", box, "--moving-plate", ",".join(f"{v:.1f}" for v in vertices),
        "--plate-pattern", "3,7", "--plate-motion", "similarity", "--plate-square-mm", "0.67",
        "--machine-log", str(folder / "machine.csv"),
        "--log-columns", "Time,1,Crosshead", "--frame-interval", str(INTERVAL),
        "--width-mm", "15", "--thickness-mm", "0.1", "--clamp-length-mm", "7",
    ]  # fmt: skip


def _params(seq) -> Parameters:
    return Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)


def _project(seq, folder: Path, flags: list[str], name: str = "p.json") -> Path:
    """A saved project of the lab's frames with the rig settings of ``analyze`` ``flags``."""
    args = build_parser().parse_args(["analyze", "x", "--out", "x", *flags])
    record = rig_record(options_of_flags(args), folder)
    project = new_project(folder / "frames", seq.corners, _params(seq), None, folder / name,
                          rig=record)  # fmt: skip
    return save_project(project).path


def _analyze(seq, folder: Path, out: Path, flags: list[str]) -> None:
    p = _params(seq)
    roi = ",".join(repr(float(v)) for v in seq.corners.ravel())
    args = ["analyze", str(folder / "frames"), "--roi", roi, "--res", repr(p.res_px_per_mm),
            "--dot-mm", repr(p.dot_mm), "--out", str(out), "--quiet", *flags]  # fmt: skip
    assert main(args) == 0


def _assert_same(run: Path, analyzed: Path) -> None:
    """Every file analyze writes, equal; summary.json less analyze's geometry report."""
    for name in ("markers.csv", "strain.csv", "sync.png", "force_strain.png",
                 "local_strain_force.csv"):  # fmt: skip
        assert (run / name).read_bytes() == (analyzed / name).read_bytes(), name
    for name in ("sync.json", "tensile.json"):
        assert json.loads((run / name).read_text()) == json.loads((analyzed / name).read_text())
    summary_run, summary_cli = (
        json.loads((d / "summary.json").read_text()) for d in (run, analyzed)
    )
    assert {k: summary_cli[k] for k in summary_run} == summary_run
    extra = {"quality", "roi_source", "lens_from", "raw_route", "strain_axes"}
    assert set(summary_cli) - set(summary_run) == extra
    for name in ("fields.npz", "plates.npz"):
        with np.load(run / name) as a, np.load(analyzed / name) as b:
            assert set(a.files) == set(b.files), name
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name} {key}")


def test_run_and_batch_apply_the_rig_as_analyze_does(rig_lab, tmp_path, capsys):
    seq, folder = rig_lab
    flags = _flags(seq, folder)
    path = _project(seq, folder, flags)
    saved = json.loads(path.read_text())["rig"]
    assert saved["machine_log"]["path"] == "machine.csv"  # below the project: relative
    assert saved["machine_log"]["size"] == (folder / "machine.csv").stat().st_size
    assert saved["fixed_plate"] == list(map(float, flags[1].split(",")))
    assert np.array(saved["moving_plate"]).shape == (4, 2)
    assert saved["log_columns"] == {"time": "Time", "force": 1, "crosshead": "Crosshead"}
    assert (saved["plate_pattern"], saved["plate_motion"]) == ([3, 7], "similarity")
    assert saved["frame_interval_s"] == INTERVAL and saved["time_shift_s"] is None
    assert [saved[k] for k in ("width_mm", "thickness_mm", "clamp_length_mm")] == [15, 0.1, 7]

    _analyze(seq, folder, tmp_path / "analyze", flags)
    assert main(["run", str(path), "--quiet"]) == 0
    assert "results in" in capsys.readouterr().out
    out = results_dir(path)
    assert sorted(p.name for p in out.iterdir()) == sorted([*STANDARD, *MACHINE, ".paperstrain"])
    _assert_same(out, tmp_path / "analyze")
    with open(out / "strain.csv") as f:
        header = f.readline().strip().split(",")
    assert tuple(header[: len(STRAIN_COLUMNS)]) == STRAIN_COLUMNS and "force_n" in header
    sync = json.loads((out / "sync.json").read_text())
    assert abs(sync["dt_s"] - DT) < 0.1 * INTERVAL
    done = json.loads((out / "done.json").read_text())
    assert set(done["files"]) == set(STANDARD[:-1] + MACHINE)
    assert results_current(path)

    # batch: one dask task per project, the same files; a second batch skips it.
    batch = ["batch", str(path), "--workers", "1", "--out-root", str(tmp_path / "b"), "--quiet"]
    assert main(batch) == 0
    _assert_same(tmp_path / "b" / "p.results", tmp_path / "analyze")
    capsys.readouterr()
    assert main(batch) == 0
    assert "results up to date, not rerun" in capsys.readouterr().out


def test_a_given_time_shift_and_a_moved_project(rig_lab, tmp_path):
    seq, lab_folder = rig_lab
    folder = Path(shutil.copytree(lab_folder / "frames", tmp_path / "lab" / "frames")).parent
    shutil.copy(lab_folder / "machine.csv", folder)
    flags = [
        "--machine-log",
        str(folder / "machine.csv"),
        "--frame-interval",
        "1",
        "--time-shift",
        "1.37",
        "--fixed-plate",
        ",".join(map(str, seq.fixed_region)),
    ]
    _project(seq, folder, flags)
    moved = Path(shutil.move(folder, tmp_path / "elsewhere"))
    run_project(moved / "p.json")
    assert results_current(moved / "p.json")
    # analyze with the log where it is now: the same results.
    flags[1] = str(moved / "machine.csv")
    _analyze(seq, moved, tmp_path / "analyze", flags)
    for name in ("strain.csv", "markers.csv", "tensile.json", "force_strain.png",
                 "local_strain_force.csv"):  # fmt: skip
        assert (moved / "p.results" / name).read_bytes() == (
            tmp_path / "analyze" / name
        ).read_bytes()
    sync = json.loads((moved / "p.results" / "sync.json").read_text())
    assert sync["dt_s"] == DT and sync["found"] is False
    # Saved into another folder: the log's path is rewritten for it, as the frames' are.
    (tmp_path / "copies").mkdir()
    copy = save_project(load_project(moved / "p.json"), tmp_path / "copies" / "p.json")
    assert copy.rig.machine_log.path == (moved / "machine.csv").as_posix()
    assert rig_options(load_project(copy.path)).log_path == moved / "machine.csv"
    assert not (moved / "p.results" / "sync.png").exists()  # no shift found, nothing to plot


def test_the_machine_log_is_checked_like_a_frame(rig_lab, tmp_path):
    seq, lab_folder = rig_lab
    folder = Path(shutil.copytree(lab_folder, tmp_path / "lab"))
    path = _project(seq, folder, _flags(seq, folder))
    log = folder / "machine.csv"
    log.write_text(log.read_text().replace("0.00,0.00000", "0.00,0.00001"))
    with pytest.warns(
        FrameChangedWarning, match=r"machine log machine\.csv listed in p\.json changed"
    ):
        load_project(path)
    log.unlink()
    with pytest.raises(
        ProjectError, match=r"machine log machine\.csv listed in p\.json not found"
    ):
        load_project(path)
    assert main(["run", str(path), "--quiet"]) == 2
    # The analysis key follows the rig section, not only the frames.
    project = load_project(path, check_frames=False)
    other = project.updated(rig=project.rig.model_copy(update={"width_mm": 16.0}))
    assert other.analysis_key() != project.analysis_key()
    assert project.updated(rig=None).rig is None and project.updated().rig == project.rig


def test_results_without_the_rig_applied_are_refused(rig_lab, tmp_path):
    seq, lab_folder = rig_lab
    folder = Path(shutil.copytree(lab_folder, tmp_path / "lab"))
    path = _project(seq, folder, _flags(seq, folder))
    analysis = run_project(path)
    with pytest.raises(ProjectError, match="need the rig applied"):
        save_results(load_project(path), analysis, tmp_path / "partial")
    assert not (tmp_path / "partial").exists()
    # A rerun replaces a results folder holding the plate and machine files: they are
    # results, not the user's files.
    before = (results_dir(path) / "sync.json").stat().st_ino
    run_project(path)
    assert (results_dir(path) / "sync.json").stat().st_ino != before
    assert results_current(path)


def test_old_project_files_load_and_run_the_same(rig_lab, tmp_path):
    seq, lab_folder = rig_lab
    folder = Path(shutil.copytree(lab_folder / "frames", tmp_path / "lab" / "frames")).parent
    path = _project(seq, folder, [])
    data = json.loads(path.read_text())
    assert data["rig"] is None
    # As the first version-1 files were written: no "rig" key, free-form machine links.
    del data["rig"]
    data["machine"] = {"path": "machine/test1.csv", "columns": {"force": "Kraft [N]"}}
    old = folder / "old.json"
    old.write_text(json.dumps(data))
    project = load_project(old)
    assert project.rig is None and project.machine["columns"] == {"force": "Kraft [N]"}
    assert project.analysis_key() == load_project(path).analysis_key()
    run_project(old)
    names = sorted(p.name for p in results_dir(old).iterdir())
    assert names == sorted([*STANDARD, ".paperstrain"])
    assert results_current(old)


# --- The loader against corrupted rig sections: a valid Project or ProjectError. ---

JSON = json_values(max_list=5, max_leaves=10)
RIG_KEYS = st.sampled_from(
    "fixed_plate moving_plate plate_pattern plate_motion plate_square_mm machine_log path size "
    "mtime sha256 log_columns time force crosshead frame_interval_s time_shift_s width_mm "
    "thickness_mm clamp_length_mm".split()
)


@st.composite
def corrupted_rig(draw, valid: dict):
    """``valid`` with values replaced, keys deleted or added inside its ``rig`` section."""
    doc = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 3))):
        if not isinstance(doc.get("rig"), dict):
            doc["rig"] = draw(JSON)
            continue
        where = draw(st.sampled_from(list(locations(doc["rig"], ("rig",)))))
        if where == ("rig",):
            doc["rig"] = draw(JSON)
            continue
        # A replacement may come from elsewhere in the section.
        damage_at(draw, doc, where, valid["rig"], JSON, RIG_KEYS | st.text(max_size=8))
    return doc


@pytest.fixture(scope="module")
def rig_project(rig_lab, tmp_path_factory):
    seq, lab_folder = rig_lab
    folder = Path(shutil.copytree(lab_folder, tmp_path_factory.mktemp("fuzz") / "lab"))
    return _project(seq, folder, _flags(seq, folder))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_loader_on_corrupted_rig_sections(rig_project, data):
    valid = json.loads(rig_project.read_text())
    doc = data.draw(corrupted_rig(valid))
    target = rig_project.with_name("fuzz_rig.json")
    target.write_text(json.dumps(doc))
    project = load_or_project_error(target)
    if project is None:
        return
    project.analysis_key()
    options = rig_options(project)
    assert (options is None) == (project.rig is None)
    if options is not None:
        assert isinstance(options.applies(), bool)
        # The options give back the very section (the log fingerprinted afresh).
        again = rig_record(options, target.parent)
        assert again.model_copy(update={"machine_log": project.rig.machine_log}) == project.rig
