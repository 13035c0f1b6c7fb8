"""A results folder damaged in place is never read as current results.

A disk error or an editor saving over a result file can keep its size, which is all
``done.json`` used to record. It now records each file's SHA-256 too, so such a folder
is "not current": napari does not show it and ``batch`` runs the project again. A folder
written before the digests (sizes only) that fails to parse gives a one-line error
naming the file.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from _frames import write_tiffs
from napari_paperstrain.engine import Parameters, synth
from napari_paperstrain.project import (
    ProjectError,
    load_project,
    load_results,
    new_project,
    results_current,
    results_dir,
    run_project,
    save_project,
)
from napari_paperstrain.workflow import DONE_FILE, RESULT_FILES, read_done


@pytest.fixture(scope="module")
def ran(tmp_path_factory) -> tuple[Path, Path]:
    """A project run once: (its frames folder, a pristine copy of its results folder)."""
    seq = synth.demo_sequence(n_frames=4)
    root = tmp_path_factory.mktemp("ran")
    frames = write_tiffs(seq.frames, root / "frames")
    params = Parameters(dot_mm=0.25)
    path = save_project(new_project(frames, seq.corners, params, None, root / "p.json")).path
    run_project(path)
    return path, Path(shutil.copytree(results_dir(path), root / "pristine"))


@pytest.fixture
def project(ran, tmp_path) -> Path:
    """A fresh copy of the run project, with its frames and results."""
    path, _ = ran
    for name in ("frames", "p.json", results_dir(path).name):
        src = path.parent / name
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, tmp_path / name)
    return tmp_path / "p.json"


def _damage(path: Path, junk: bytes) -> None:
    """Overwrite bytes in the middle of ``path``, keeping its size."""
    data = bytearray(path.read_bytes())
    at = len(data) // 3
    data[at : at + len(junk)] = junk
    path.write_bytes(bytes(data))


def _without_digests(folder: Path) -> None:
    """``done.json`` as folders written before the digests held it: sizes only."""
    done = json.loads((folder / DONE_FILE).read_text())
    del done["sha256"]
    (folder / DONE_FILE).write_text(json.dumps(done, indent=2))


def test_done_records_a_digest_of_every_listed_file(project):
    done = read_done(results_dir(project))
    assert done is not None and set(done["sha256"]) == set(done["files"])
    assert RESULT_FILES - {DONE_FILE} <= set(done["files"])
    assert all(len(h) == 64 for h in done["sha256"].values())


@pytest.mark.parametrize("name", ["markers.csv", "strain.csv", "summary.json", "fields.npz"])
@pytest.mark.parametrize("junk", [b"\0" * 40, b'x,y;{}[]"\n' * 4], ids=["zeros", "text"])
def test_a_file_damaged_in_place_makes_the_results_not_current(project, name, junk):
    folder = results_dir(project)
    assert results_current(project)
    size = (folder / name).stat().st_size
    _damage(folder / name, junk)
    assert (folder / name).stat().st_size == size  # what the sizes alone could not see
    assert read_done(folder) is None
    assert not results_current(project)
    assert load_results(load_project(project)) is None
    # A rerun writes the folder whole again, and it is current.
    run_project(project)
    assert results_current(project)


def test_a_folder_of_sizes_only_is_still_current_when_intact(project, ran):
    _, pristine = ran
    folder = results_dir(project)
    _without_digests(folder)
    assert results_current(project)
    back = load_results(load_project(project))
    with np.load(pristine / "fields.npz") as fields:
        np.testing.assert_array_equal(back.positions, fields["positions_px"])


def test_a_folder_of_sizes_only_with_a_damaged_marker_file_names_it(project):
    folder = results_dir(project)
    _damage(folder / "markers.csv", b"x,y;{}[]" * 5)
    _without_digests(folder)
    with pytest.raises(ProjectError) as excinfo:
        load_results(load_project(project))
    message = str(excinfo.value)
    assert len(message.splitlines()) == 1
    assert "markers.csv cannot be read at line " in message
    assert message.endswith("run the project again")


def test_a_folder_of_sizes_only_with_damaged_events_names_the_folder(project):
    folder = results_dir(project)
    summary = folder / "summary.json"
    text = summary.read_text()
    summary.write_text(text.replace('"gaps"', '"gapz"', 1))  # same size, key lost
    _without_digests(folder)
    with pytest.raises(ProjectError, match=r"summary\.json has no readable tracking events"):
        load_results(load_project(project))


def _reads_within(seconds: float, folder: Path):
    """``read_done(folder)``, failing (not hanging) when it does not return in time."""
    import threading

    box: list = []
    worker = threading.Thread(target=lambda: box.append(read_done(folder)), daemon=True)
    worker.start()
    worker.join(seconds)
    assert not worker.is_alive(), f"read_done did not return within {seconds} s"
    return box[0]


@pytest.mark.parametrize(
    "change",
    [
        lambda d, outside: d["files"].update({"../../../../../../../../dev/zero": 0}),
        lambda d, outside: d["files"].update({"../secret.txt": outside.stat().st_size}),
        lambda d, outside: d["files"].update({str(outside): outside.stat().st_size}),
        lambda d, outside: d.update(warnings=5),
        lambda d, outside: d.update(frames="many"),
        lambda d, outside: d.update(nu0=[0.25]),
        lambda d, outside: d["files"].update({"markers.csv": -1}),
        lambda d, outside: d["files"].pop("fields.npz"),
        lambda d, outside: d["sha256"].update({"markers.csv": "not a digest"}),
        lambda d, outside: d.update(files=[]),
    ],
    ids=[
        "dev-zero",
        "above",
        "absolute",
        "warnings-int",
        "frames-text",
        "nu0-list",
        "negative-size",
        "file-missing-from-list",
        "bad-digest",
        "files-list",
    ],
)
def test_a_crafted_done_json_is_not_current_and_reads_nothing_outside(project, change):
    folder = results_dir(project)
    outside = project.parent / "secret.txt"  # beside the results folder, never to be read
    outside.write_text("the user's")
    done = json.loads((folder / DONE_FILE).read_text())
    change(done, outside)
    if "../secret.txt" in done["files"]:
        done["sha256"]["../secret.txt"] = __import__("hashlib").sha256(b"the user's").hexdigest()
    (folder / DONE_FILE).write_text(json.dumps(done))
    assert _reads_within(10, folder) is None
    assert not results_current(project)


def test_a_symlink_in_the_results_folder_is_never_read_through(project):
    folder = results_dir(project)
    done = json.loads((folder / DONE_FILE).read_text())
    (folder / "zero.bin").symlink_to("/dev/zero")
    done["files"]["zero.bin"] = 0
    done["sha256"]["zero.bin"] = "0" * 64
    (folder / DONE_FILE).write_text(json.dumps(done))
    assert _reads_within(10, folder) is None


def test_the_done_json_a_run_writes_is_read(project):
    done = read_done(results_dir(project))
    assert done is not None and set(RESULT_FILES) - {DONE_FILE} <= set(done["files"])
    assert results_current(project)
