"""``paperstrain project new|show|set`` and ``analyze --save-project``: projects without napari.

Frames are the engine's demo test (5 frames, 0 to 4 % strain, Poisson's ratio 0.25)
written as 16-bit TIFFs, one copy per "strip" folder, as a lab testing a strip after
another would have them.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from _frames import write_tiffs
from _results import assert_same_results
from napari_paperstrain.cli import main
from napari_paperstrain.engine import Parameters, setup_first_frame, synth
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.project import (
    load_project,
    new_project,
    results_current,
    results_dir,
    run_project,
    save_project,
)

N_FRAMES = 5
# |nu0 - 0.25| of these projects: measured 0.0004 in 2026-12 (test_batch's tolerance).
NU0_TOL = 0.005
# analyze's summary.json keys that run does not write (its geometry report).
ANALYZE_ONLY = {"quality", "roi_source", "roi_proposed_px", "roi_proposed_grid", "lens_from",
                "raw_route", "strain_axes"}  # fmt: skip


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """The demo's first frames as 16-bit TIFFs."""
    seq = synth.demo_sequence(n_frames=N_FRAMES)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _strip(sequence, folder: Path) -> Path:
    """A copy of the frames in ``folder/frames``."""
    return Path(shutil.copytree(sequence[1], folder / "frames"))


def _assert_same_as_analyze(run: Path, analyzed: Path) -> None:
    """Every file analyze writes, equal; summary.json less analyze's geometry report."""
    for name in ("markers.csv", "strain.csv"):
        assert (run / name).read_bytes() == (analyzed / name).read_bytes(), name
    a, b = (json.loads((d / "summary.json").read_text()) for d in (run, analyzed))
    assert set(b) - set(a) <= ANALYZE_ONLY and {k: b[k] for k in a} == a
    with np.load(run / "fields.npz") as fa, np.load(analyzed / "fields.npz") as fb:
        assert set(fa.files) == set(fb.files)
        for key in fa.files:
            np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.slow
def test_fifty_strips_made_by_a_loop_then_batch(sequence, tmp_path, capsys):
    lab = tmp_path / "lab"
    folders = [lab / f"strip{i:02d}" for i in range(1, 4)]
    for folder in folders:  # the README's loop, one strip folder after another
        frames = _strip(sequence, folder)
        flags = [str(frames), "--dot-mm", "0.25", "-o", str(folder / "p.json")]
        assert main(["project", "new", *flags]) == 0
    out = capsys.readouterr().out
    assert out.count("ROI proposed from the grid (15 x 12 dots)") == 3
    assert out.count("grid 15 x 12 dots, 180 found in frame 0") == 3
    saved = json.loads((folders[0] / "p.json").read_text())
    assert saved["frames"][0]["path"] == "frames/IMG_1.tif"  # relative: the folder moves
    assert saved["corrections"] == {"deleted": [], "forced": []} and saved["rig"] is None

    # Dry run: all never run; nothing is started or written.
    assert main(["batch", str(lab), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["project", "action", "state", "why"]
    assert [line.split()[:3] for line in lines[1:4]] == [
        [f"strip{i:02d}/p.json", "run", "never"] for i in range(1, 4)
    ]
    assert lines[4] == "3 projects: 3 would run, 0 current (dry run)"
    assert not any(results_dir(f / "p.json").exists() for f in folders)

    assert main(["batch", str(lab / "strip*" / "p.json"), "--workers", "2", "--quiet"]) == 0
    rows = capsys.readouterr().out.splitlines()[1:4]
    for row in rows:
        _, frames, markers, nu0, status = row.split(maxsplit=4)
        assert (frames, markers, status) == (str(N_FRAMES), "180", "ok")
        assert abs(float(nu0) - 0.25) < NU0_TOL, nu0

    # analyze with the same flags writes the same files as the project's run.
    roi_flags = ["--dot-mm", "0.25", "--out", str(tmp_path / "analyze"), "--quiet"]
    assert main(["analyze", str(folders[0] / "frames"), *roi_flags]) == 0
    _assert_same_as_analyze(results_dir(folders[0] / "p.json"), tmp_path / "analyze")

    # One strip edited afterwards: the dry run names it stale, the others current.
    assert main(["project", "set", str(folders[1] / "p.json"), "--param", "base_m=3"]) == 0
    capsys.readouterr()
    assert main(["batch", str(lab), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    states = {line.split()[0]: line.split(maxsplit=3)[1:] for line in lines[1:4]}
    assert states["strip01/p.json"][:2] == ["skip", "current"]
    assert states["strip02/p.json"][:2] == ["run", "stale"]
    assert "parameters" in states["strip02/p.json"][2]
    assert lines[4] == "3 projects: 1 would run, 2 current (dry run)"


def test_batch_takes_folders_and_patterns(sequence, tmp_path, capsys):
    lab = tmp_path / "lab"
    for name in ("a", "b/deeper"):
        frames = _strip(sequence, lab / name)
        project = new_project(frames, sequence[0].corners, Parameters(dot_mm=0.25), None,
                              lab / name / "p.json")  # fmt: skip
        save_project(project)
    run_project(lab / "a" / "p.json")  # its results hold JSON files too: not projects
    (lab / "notes.json").write_text('{"strip": "a"}')  # JSON, but no project
    assert main(["batch", str(lab), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[:2] for line in lines[1:3]] == [["a/p.json", "skip"],
                                                         ["b/deeper/p.json", "run"]]  # fmt: skip
    assert main(["batch", str(lab / "**" / "p.json"), "--dry-run"]) == 0
    assert capsys.readouterr().out.splitlines()[1:3] == lines[1:3]
    # A folder or pattern naming no project is one line, before any cluster starts.
    (tmp_path / "empty").mkdir()
    for given, message in ((tmp_path / "empty", "holds no project file"),
                           (lab / "*" / "q.json", "matches no project file")):  # fmt: skip
        assert main(["batch", str(given), "--dry-run"]) == 2
        assert message in _error_line(capsys)


@pytest.mark.slow
def test_project_new_checks_as_analyze_does(sequence, tmp_path, capsys):
    frames = _strip(sequence, tmp_path)
    target = tmp_path / "p.json"
    cases = [
        (["--roi", "1,2,3"], "--roi needs 8 values"),
        (["--base-m", "0"], "base m must be an integer >= 1"),
        (["--res", "1e9"], "res_px_per_mm (--res) must be"),
        (["--roi", "0,0,0,300,300,300,300,0"], "not on a dot"),
        (["--base-m", "7"], "too few for a strain base"),
        (["--raw-route", "linear"], "a project reads its frames by the auto route"),
        (["--local-node", "3,4", "--machine-log", str(tmp_path / "m.csv")], "--local-node"),
        (["--machine-log", str(tmp_path / "m.csv")], "m.csv"),
    ]
    for flags, message in cases:
        assert main(["project", "new", str(frames), "-o", str(target), *flags]) == 2, flags
        line = _error_line(capsys)
        assert line.startswith("paperstrain project new: error: ") and message in line, line
        assert not target.exists()
    assert main(["project", "new", str(frames), "-o", str(tmp_path)]) == 2
    assert "is a folder" in _error_line(capsys)
    assert main(["project", "new", str(frames), "-o", str(tmp_path / "no" / "p.json")]) == 2
    assert "does not exist" in _error_line(capsys)
    # An existing project is never replaced unless asked.
    assert main(["project", "new", str(frames), "-o", str(target), "--dot-mm", "0.25"]) == 0
    before = target.read_bytes()
    assert main(["project", "new", str(frames), "-o", str(target), "--base-m", "3"]) == 2
    assert "the file exists" in _error_line(capsys) and target.read_bytes() == before
    flags = ["project", "new", str(frames), "-o", str(target), "--base-m", "3", "--force"]
    assert main(flags) == 0
    assert load_project(target).parameters().base_m == 3


def test_analyze_saves_the_project_it_ran(sequence, tmp_path, capsys):
    frames = _strip(sequence, tmp_path / "lab")
    roi = ",".join(repr(float(v)) for v in sequence[0].corners.ravel())
    path = tmp_path / "lab" / "p.json"
    flags = [str(frames), "--roi", roi, "--dot-mm", "0.25", "--base-m", "3", "--quiet"]
    assert (
        main(["analyze", *flags, "--out", str(tmp_path / "a"), "--save-project", str(path)]) == 0
    )
    assert f"project saved to {path}" in capsys.readouterr().out
    p = load_project(path)
    assert p.parameters() == Parameters(dot_mm=0.25, base_m=3)
    assert p.roi_corners == tuple(map(tuple, sequence[0].corners.tolist()))
    run_project(path)
    _assert_same_as_analyze(results_dir(path), tmp_path / "a")
    # The same flags to project new: the same project, but for its times.
    assert main(["project", "new", *flags[:-1], "-o", str(tmp_path / "lab" / "q.json")]) == 0
    q = load_project(tmp_path / "lab" / "q.json")
    assert q.analysis_key() == p.analysis_key() and q.frames == p.frames
    # An existing project file is refused before anything is tracked or written.
    before = path.read_bytes()
    assert (
        main(["analyze", *flags, "--out", str(tmp_path / "b"), "--save-project", str(path)]) == 2
    )
    assert "the file exists" in _error_line(capsys)
    assert path.read_bytes() == before and not (tmp_path / "b").exists()
    flags = [*flags, "--raw-route", "mosaic", "--out", str(tmp_path / "b")]
    assert main(["analyze", *flags, "--save-project", str(tmp_path / "r.json")]) == 2
    assert "auto route" in _error_line(capsys) and not (tmp_path / "b").exists()


def test_project_show_says_what_it_holds_and_why_results_are_stale(sequence, tmp_path, capsys):
    frames = _strip(sequence, tmp_path / "lab")
    path = tmp_path / "lab" / "p.json"
    assert main(["project", "new", str(frames), "-o", str(path), "--dot-mm", "0.25",
                 "--notes", "strip 7, batch B"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["project", "show", str(path)]) == 0
    text = capsys.readouterr().out
    assert "5 (IMG_1.tif to IMG_5.tif" in text and "all present and unchanged" in text
    assert "dot_mm 0.25" in text and "strip 7, batch B" in text
    assert "results     never run: no results in p.results" in text

    def shown() -> dict:
        assert main(["project", "show", str(path), "--json"]) == 0
        return json.loads(capsys.readouterr().out)

    s = shown()
    assert s["frames"]["count"] == N_FRAMES and s["frames"]["missing"] == []
    assert s["parameters"] == Parameters(dot_mm=0.25).to_dict() | {"lens_coefficients": None}
    assert s["results"]["state"] == "never run"
    run_project(path)
    s = shown()
    assert s["results"]["state"] == "current" and s["results"]["done"]["frames"] == N_FRAMES
    # The notes are no input of the results: they stay current.
    assert main(["project", "set", str(path), "--notes", "jaw slipped"]) == 0
    assert capsys.readouterr().out == "project p.json: notes changed; saved\n"
    assert shown()["results"]["state"] == "current"
    # A frame re-exported: changed, stale, and why.
    frame = frames / "IMG_2.tif"
    frame.write_bytes(frame.read_bytes()[:-2] + b"\x00\x01")
    s = shown()
    assert s["results"]["state"] == "stale" and "IMG_2.tif" in s["results"]["why"]
    assert len(s["frames"]["changed"]) == 1
    frame.unlink()
    s = shown()
    assert s["frames"]["missing"] == ["IMG_2.tif"] and "1 file(s) missing" in s["results"]["why"]
    assert main(["project", "show", str(tmp_path / "nothing.json")]) == 2
    assert "not found" in _error_line(capsys)


def _node_to_place(path: Path, node: tuple[int, int]) -> tuple[np.ndarray, object]:
    """The dot of ``node`` in frame 0 of the project, and the first frame's setup."""
    p = load_project(path)
    first = setup_first_frame(read_frame(p.frame_paths()[0]), np.array(p.roi_corners), p.params)
    return first.assignment.positions[node], first


@pytest.mark.slow
def test_project_set_places_and_deletes_nodes_as_napari_does(sequence, tmp_path, capsys):
    frames = _strip(sequence, tmp_path)
    path = tmp_path / "p.json"
    assert main(["project", "new", str(frames), "-o", str(path), "--dot-mm", "0.25"]) == 0
    dot, first = _node_to_place(path, (2, 3))
    click = dot + np.array([0.9, -0.7])  # a click a pixel off the dot, as by hand
    place = f"2,3={float(click[0])!r},{float(click[1])!r}"
    assert main(["project", "set", str(path), "--delete-node", "5,6", "--place-node", place]) == 0
    out = capsys.readouterr().out
    assert "node 2,3 placed at" in out and "on its dot at" in out
    c = load_project(path).corrections()
    assert c == Corrections(deleted=((5, 6),), forced=((2, 3, *click),))
    # The engine refines the click onto the dot: within 0.05 px of where it found the dot
    # unaided (measured 0.004 px in 2026-12).
    again, _ = _node_to_place(path, (2, 3))
    p = load_project(path)
    placed = setup_first_frame(read_frame(p.frame_paths()[0]), np.array(p.roi_corners),
                               p.params, c).assignment  # fmt: skip
    assert np.hypot(*(placed.positions[2, 3] - dot)) < 0.05
    assert not placed.valid[5, 6] and again.tolist() == dot.tolist()
    # A deleted node placed again takes its dot back; deleting it twice changes nothing.
    assert main(["project", "set", str(path), "--delete-node", "5,6"]) == 0
    assert "already as given; not written" in capsys.readouterr().out
    # The project runs as one made through the Python API with the same corrections.
    api = new_project(frames, p.roi_corners, p.params, c, tmp_path / "api.json")
    save_project(api)
    run_project(path)
    run_project(tmp_path / "api.json")
    assert_same_results(results_dir(path), results_dir(tmp_path / "api.json"))
    assert results_current(path)
    # A node placed by hand can be deleted, a deleted one placed again (napari's edits).
    back = f"5,6={float(placed.positions[4, 6][0]) + 22.0!r},{float(placed.positions[4, 6][1])!r}"
    assert main(["project", "set", str(path), "--delete-node", "2,3", "--place-node", back]) == 0
    c = load_project(path).corrections()
    assert c.deleted == ((2, 3),) and [f[:2] for f in c.forced] == [(5, 6)]
    assert main(["project", "set", str(path), "--reset-corrections"]) == 0
    assert load_project(path).corrections() == Corrections()
    assert not results_current(path)
    assert first.assignment.valid.all()  # every node had its dot before the corrections


BAD_SET = [
    (["--delete-node", "15,0"], "deleted node 15,0 is not on the grid of 15 x 12 nodes"),
    (["--delete-node", "0,-1"], "give the node as grid_row,grid_col"),
    (["--delete-node", "a,b"], "give the node as grid_row,grid_col"),
    (["--place-node", "3,12=100,100"], "placed node 3,12 is not on the grid"),
    (["--place-node", "3,4=100"], "give R,C=Y,X"),
    (["--place-node", "3,4=nan,100"], "give R,C=Y,X"),
    (["--place-node", "3,4"], "give R,C=Y,X"),
    (["--place-node", "3,4=1e9,5"], "more than half a pitch"),
    (["--place-node", "3,4=DOT:2,3"], "is on the dot of node 2,3"),
    (["--place-node", "3,4=DOT:3,4", "--delete-node", "3,4"], "both deleted and placed"),
    (["--param", "base_m=2.5"], "parameter base_m=2.5: Input should be a valid integer"),
    (["--param", "base_m=true"], "parameter base_m=true: Input should be a valid integer"),
    (["--param", 'res_px_per_mm="22"'], "Input should be a valid number"),
    (["--param", "geometry=tilted"], "geometry 'tilted' is not one of scale, projective"),
    (["--param", "dot_mm=2"], "dot_mm (--dot-mm) must be a number from"),
    (["--param", "lens_distortion=true"], "needs geometry 'projective'"),
    (["--param", "spacing=1"], "parameter 'spacing' does not exist"),
    (["--param", "base_m"], "give FIELD=VALUE"),
    (["--roi", "1,2,3"], "--roi needs 8 values"),
    (["--roi", "a,b,c,d,e,f,g,h"], "not numbers"),
    (["--roi", "0,0,0,300,300,300,300,0"], "not on a dot"),
    (["--base-m", "3"], "unrecognized arguments: --base-m 3"),
    ([], "nothing to change"),
]


def _exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return int(exc.code)


def _dot(positions: np.ndarray, flag: str) -> str:
    """``DOT:r,c`` in ``flag`` replaced by the (row, col) px of that node's dot."""
    if "DOT:" not in flag:
        return flag
    head, node = flag.split("DOT:")
    r, c = map(int, node.split(","))
    return head + ",".join(repr(float(v)) for v in positions[r, c])


@pytest.fixture(scope="module")
def corrected(sequence, tmp_path_factory):
    """A project of the frames with node (5, 6) deleted, and its frame-0 dots."""
    folder = tmp_path_factory.mktemp("corrected")
    frames = _strip(sequence, folder)
    project = new_project(frames, sequence[0].corners, Parameters(dot_mm=0.25),
                          Corrections(deleted=((5, 6),)), folder / "p.json")  # fmt: skip
    path = save_project(project).path
    return path, _node_to_place(path, (0, 0))[1].assignment.positions


@pytest.mark.parametrize(("flags", "message"), BAD_SET, ids=[m for _, m in BAD_SET])
def test_every_bad_input_of_project_set_leaves_the_file_as_it_was(
    flags, message, corrected, tmp_path, capsys
):
    path = save_project(load_project(corrected[0]), tmp_path / "p.json").path
    flags = [_dot(corrected[1], f) for f in flags]
    before, mtime = path.read_bytes(), path.stat().st_mtime_ns
    assert _exit_code(["project", "set", str(path), *flags]) == 2
    line = _error_line(capsys)
    # argparse's own errors come from the paperstrain parser, the others from the command.
    assert line.startswith("paperstrain") and "error: " in line and message in line, line
    assert path.read_bytes() == before and path.stat().st_mtime_ns == mtime
    assert os.listdir(tmp_path) == ["p.json"]  # no temporary file left
