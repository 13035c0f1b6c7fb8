"""Projects made or edited on the command line open in napari as if saved there, and back.

The frames are the 7-frame demo written as 16-bit TIFFs and opened with the plugin's
reader; every napari step goes through the real widgets. Results are compared byte for
byte (``_results.assert_same_results``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _project_widget import open_widget, save

from _frames import write_tiffs
from _results import assert_same_results
from napari_paperstrain.cli import main
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.gui import GRID_LAYER, ROI_LAYER
from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget
from napari_paperstrain.project import load_project, results_current, results_dir

pytestmark = pytest.mark.gui


@pytest.fixture
def frames(short_demo, tmp_path) -> Path:
    """The 7-frame demo as a camera would store it, in ``lab/frames``."""
    return write_tiffs(short_demo.frames, tmp_path / "lab" / "frames", "IMG_{:02d}.tif")


def _open(widget: PaperStrainWidget, path: Path, qtbot) -> None:
    with qtbot.waitSignal(widget.project.opened, timeout=60000):
        assert widget.project.open_from(path) is not None
    qtbot.waitUntil(lambda: widget.project.worker is None, timeout=10000)
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=20000)


def _same_inputs(a: Path, b: Path) -> None:
    """Two project files hold the same frames, ROI, parameters, corrections and rig."""
    pa, pb = load_project(a), load_project(b)
    assert pa.frames == pb.frames and pa.roi_corners == pb.roi_corners
    assert pa.parameters() == pb.parameters() and pa.corrections() == pb.corrections()
    assert pa.rig == pb.rig and pa.analysis_key() == pb.analysis_key()


def _dot(state, node: tuple[int, int], offset=(0.0, 0.0)) -> str:
    y, x = state.first.assignment.positions[node] + np.asarray(offset)
    return f"{node[0]},{node[1]}={float(y)!r},{float(x)!r}"


def test_a_cli_project_opens_in_napari_and_saves_back_the_same(
    make_napari_viewer, frames, qtbot, tmp_path, capsys
):
    lab = tmp_path / "lab"
    cli = lab / "cli.json"
    # The automatic ROI; RES, dot and threshold as napari's preview fills them in.
    assert main(["project", "new", str(frames), "-o", str(cli), "--estimate"]) == 0
    assert main(["project", "set", str(cli), "--delete-node", "5,6"]) == 0
    assert main(["run", str(cli), "--quiet"]) == 0
    capsys.readouterr()

    gui = open_widget(make_napari_viewer)
    _open(gui, cli, qtbot)
    p = load_project(cli)
    np.testing.assert_array_equal(gui.state.corners, np.array(p.roi_corners))
    assert gui.tune.parameters() == gui.state.params == p.parameters()
    assert gui.state.corrections == Corrections(deleted=((5, 6),))
    assert "1 node(s) deleted, 0 placed by hand" in gui.correct.status.text()
    assert not gui.state.first.assignment.valid[5, 6]
    # Its results were current: shown without tracking, as for a project saved in napari.
    assert gui.state.analysis_is_current()
    with np.load(results_dir(cli) / "fields.npz") as fields:
        np.testing.assert_array_equal(gui.state.analysis.positions, fields["positions_px"])

    # Saved from napari: the same inputs, and results identical to the command line's.
    saved = lab / "gui.json"
    save(gui, saved, qtbot)
    _same_inputs(cli, saved)
    assert_same_results(results_dir(saved), results_dir(cli))
    assert results_current(saved)
    # And run again on the command line: byte for byte the same.
    assert main(["run", str(saved), "--out", str(tmp_path / "rerun"), "--quiet"]) == 0
    assert_same_results(tmp_path / "rerun", results_dir(cli))
    capsys.readouterr()
    assert main(["project", "show", str(saved), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["results"]["state"] == "current"


def test_a_napari_project_edited_on_the_command_line_opens_with_the_edits(
    make_napari_viewer, short_demo, frames, qtbot, tmp_path, capsys
):
    lab = tmp_path / "lab"
    gui = open_widget(make_napari_viewer, frames)
    gui.roi.start_picking()
    with qtbot.waitSignal(gui.state.first_changed, timeout=20000):
        for corner in short_demo.corners:
            gui.viewer.layers[ROI_LAYER].add(corner)
    with qtbot.waitSignal(gui.state.analysis_changed, timeout=120000):
        assert gui.track.start() is not None
    qtbot.waitUntil(lambda: gui.track.worker is None, timeout=10000)
    path = lab / "napari.json"
    save(gui, path, qtbot)
    assert results_current(path)

    # analyze with the same ROI and parameters writes what napari wrote.
    roi = ",".join(repr(float(v)) for v in gui.state.corners.ravel())
    p = gui.state.params  # napari's preview filled in RES, dot and threshold
    given = ["--res", repr(p.res_px_per_mm), "--dot-mm", repr(p.dot_mm), "--threshold",
             repr(p.threshold)]  # fmt: skip
    out = tmp_path / "analyze"
    assert main(["analyze", str(frames), "--roi", roi, *given, "--out", str(out), "--quiet"]) == 0
    for name in ("markers.csv", "strain.csv"):
        assert (out / name).read_bytes() == (results_dir(path) / name).read_bytes(), name

    # On the command line: node (8, 8) deleted and its dot placed again, a pixel off, as
    # the napari test places it by hand; node (2, 3) deleted.
    place = _dot(gui.state, (8, 8), (1.2, -0.9))
    flags = ["--delete-node", "2,3", "--place-node", place]
    assert main(["project", "set", str(path), *flags]) == 0
    assert "node 8,8 placed at" in capsys.readouterr().out
    assert main(["project", "show", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["results"]["state"] == "stale"
    assert main(["run", str(path), "--quiet"]) == 0

    again = open_widget(make_napari_viewer)
    _open(again, path, qtbot)
    c = again.state.corrections
    assert c.deleted == ((2, 3),) and [f[:2] for f in c.forced] == [(8, 8)]
    assert "1 node(s) deleted, 1 placed by hand" in again.correct.status.text()
    grid = again.viewer.layers[GRID_LAYER]
    feats = grid.features
    assert not ((feats["grid_row"] == 2) & (feats["grid_col"] == 3)).any()
    assert again.state.analysis_is_current()
    # Tracked again in napari with those corrections: the very results of the command line.
    with qtbot.waitSignal(again.state.analysis_changed, timeout=120000):
        assert again.track.start() is not None
    qtbot.waitUntil(lambda: again.track.worker is None, timeout=10000)
    with np.load(results_dir(path) / "fields.npz") as fields:
        np.testing.assert_array_equal(again.state.analysis.positions, fields["positions_px"])
    save(again, lab / "tracked.json", qtbot)
    _same_inputs(path, lab / "tracked.json")
    assert_same_results(results_dir(lab / "tracked.json"), results_dir(path))
