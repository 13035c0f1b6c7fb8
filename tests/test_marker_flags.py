"""What tracking saw, in the result files: markers.csv ``flags`` and the summary's events.

Also the stderr contract for damaged RAW files through the CLI: LibRaw's own messages are
silenced, so the user sees exactly our one line.
"""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._events as synth_events
from napari_paperstrain import cli
from napari_paperstrain.engine import Parameters, analyze
from napari_paperstrain.engine.io import (
    MARKER_COLUMNS,
    marker_flags,
    open_sequence,
    read_tracking,
)
from napari_paperstrain.engine.track import MarkerFlag
from napari_paperstrain.workflow import RunResult, write_run

# The columns issue 2 fixed, in their order: ``flags`` may only come after them.
CONTRACT_COLUMNS = (
    "frame",
    "file",
    "grid_row",
    "grid_col",
    "y_px",
    "x_px",
    "y_mm",
    "x_mm",
    "dy_mm",
    "dx_mm",
    "valid",
    "strength",
)
SPECK = synth_events.Occlusion((3, 4), (4, 5, 6), "speck")
FIBRE = synth_events.Occlusion((7, 9), (3, 4, 5), "fibre")


def _roi(corners) -> str:
    return ",".join(f"{v:.2f}" for v in np.asarray(corners).ravel())


@pytest.fixture(scope="module")
def occluded(tmp_path_factory):
    """An occluded sequence analysed by ``paperstrain analyze``: (sequence, results dir).

    The sequence's frames are replaced by the TIFFs read back, as the CLI saw them.
    """
    seq = synth_events.occlusion_sequence((SPECK, FIBRE), n_frames=9)
    root = tmp_path_factory.mktemp("occluded")
    for i, frame in enumerate(seq.frames):
        image = np.round(frame * 65535).astype(np.uint16)
        tifffile.imwrite(root / f"IMG_{i + 1}.tif", image)
    out = root / "out"
    args = ["analyze", str(root), "--roi", _roi(seq.corners), "--out", str(out), "--quiet"]
    args += ["--res", str(seq.res_px_per_mm), "--dot-mm", str(seq.dot_mm)]
    assert cli.main(args) == 0
    return replace(seq, frames=list(open_sequence(root))), out


def _rows(out):
    with open(out / "markers.csv", newline="") as f:
        return list(csv.DictReader(f))


def _flags_at(rows, node):
    r, c = node
    return {
        int(x["frame"]): int(x["flags"])
        for x in rows
        if (int(x["grid_row"]), int(x["grid_col"])) == (r, c)
    }


def test_flags_follows_the_contract_columns_and_new_ones_come_last(occluded):
    _, out = occluded
    header = (out / "markers.csv").read_text().splitlines()[0].split(",")
    # Columns are only ever added at the end: flags (issue 2), then the subset
    # correlation's zncc and sigma_px (issue 16).
    assert tuple(header) == MARKER_COLUMNS == (*CONTRACT_COLUMNS, "flags", "zncc", "sigma_px")


def test_flags_name_the_hidden_the_fibre_and_the_recovered_markers(occluded):
    _, out = occluded
    rows = _rows(out)
    speck, fibre = _flags_at(rows, SPECK.node), _flags_at(rows, FIBRE.node)
    for f in SPECK.frames:
        assert speck[f] & (MarkerFlag.NOT_FOUND | MarkerFlag.WEAK)
    assert speck[7] == MarkerFlag.RECOVERED  # valid again, its own dot, nothing else
    for f in FIBRE.frames:
        assert fibre[f] & MarkerFlag.ASYMMETRIC
    assert fibre[6] & MarkerFlag.RECOVERED
    # Every other marker is clean, and flags is 0 exactly for clean valid markers.
    touched = {SPECK.node, FIBRE.node}
    for x in rows:
        node = (int(x["grid_row"]), int(x["grid_col"]))
        if node not in touched:
            assert x["flags"] == "0" and x["valid"] == "1"
        clean = int(x["flags"]) & ~int(MarkerFlag.RECOVERED) == 0
        assert (x["valid"] == "1") == clean


def test_summary_and_fields_hold_the_tracking_events(occluded):
    _, out = occluded
    info = json.loads((out / "summary.json").read_text())
    gap = {"grid_row": 3, "grid_col": 4, "first_lost_frame": 4, "recovered_frame": 7}
    assert gap in info["gaps"]
    assert {"grid_row": 7, "grid_col": 9, "first_lost_frame": 3, "recovered_frame": 6} in (
        info["gaps"]
    )
    assert info["reregistered_frames"] == [] and info["break_frame"] is None
    # The fibre's frames 3 to 5 and the speck's 4 to 6, counted in each frame.
    assert info["markers_lost_per_frame"] == [0, 0, 0, 1, 2, 2, 1, 0, 0]
    with np.load(out / "fields.npz") as fields:
        flags = fields["flags"]
    assert flags.dtype == np.uint8
    rows = _rows(out)
    for x in rows:
        index = int(x["frame"]), int(x["grid_row"]), int(x["grid_col"])
        assert int(x["flags"]) == flags[index]


def test_results_read_back_write_the_same_files(occluded, tmp_path):
    """read_tracking gives back the report, so a rewrite is byte for byte the same."""
    seq, out = occluded
    params = Parameters(res_px_per_mm=seq.res_px_per_mm, dot_mm=seq.dot_mm)
    a = analyze(seq.frames, seq.corners, params)
    names = [f"IMG_{i + 1}.tif" for i in range(len(seq.frames))]
    write_run(tmp_path / "direct", RunResult(a), names)
    back = replace(a, tracking=read_tracking(out, a.valid.shape))
    write_run(tmp_path / "again", RunResult(back), names)
    for name in ("markers.csv", "strain.csv", "summary.json"):
        again = (tmp_path / "again" / name).read_bytes()
        assert again == (tmp_path / "direct" / name).read_bytes(), name
    # The CLI's summary also holds its geometry report; its CSV files are the same.
    for name in ("markers.csv", "strain.csv"):
        assert (tmp_path / "again" / name).read_bytes() == (out / name).read_bytes(), name
    assert back.tracking.gaps == a.tracking.gaps
    with pytest.raises(ValueError, match="flags of shape"):
        read_tracking(out, (1, 2, 3))


def test_without_a_report_the_flags_follow_the_tracks(occluded):
    """E.g. after a fixed plate's compensation: invalid is NOT_FOUND, back is RECOVERED."""
    seq, _ = occluded
    params = Parameters(res_px_per_mm=seq.res_px_per_mm, dot_mm=seq.dot_mm)
    a = replace(analyze(seq.frames, seq.corners, params), tracking=None)
    flags = marker_flags(a)
    r, c = SPECK.node
    assert (flags[list(SPECK.frames), r, c] == MarkerFlag.NOT_FOUND).all()
    assert flags[7, r, c] == MarkerFlag.RECOVERED
    assert (flags[a.valid] & ~np.uint8(MarkerFlag.RECOVERED) == 0).all()


# ---------------------------------------------------------------- LibRaw's own stderr


def _damaged_raws(shared_data, tmp_path):
    """raw/broken, plus truncated real RAWs (those make LibRaw print its own line)."""
    files = sorted((shared_data / "raw" / "broken").iterdir())
    for name in ("RAW_KODAK_DC50.KDC", "imageio_Blackmagic.dng"):
        data = (shared_data / "raw" / name).read_bytes()
        cut = tmp_path / f"truncated_{name}"
        cut.write_bytes(data[: len(data) // 2])
        files.append(cut)
    return files


def test_damaged_raw_gives_exactly_one_stderr_line(shared_data, tmp_path, capfd):
    """fd-level capture: LibRaw's C-level messages would show here, Python's too."""
    for path in _damaged_raws(shared_data, tmp_path):
        out = tmp_path / "out"
        args = ["analyze", str(path), "--roi", "10,10,10,90,90,90,90,10", "--out", str(out)]
        assert cli.main([*args, "--quiet"]) == 2
        captured = capfd.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1, captured.err
        assert lines[0].startswith(f"paperstrain analyze: error: {path.name}: "), lines[0]
        assert "Unexpected end of file" not in captured.err
        assert captured.out == ""


def test_stderr_is_restored_after_a_damaged_raw(shared_data, tmp_path, capfd):
    """What is written to fd 2 after (and beside) a decode still reaches the user."""
    import os

    from napari_paperstrain.engine import FrameError
    from napari_paperstrain.engine.io import libraw_quiet, read_frame

    path = _damaged_raws(shared_data, tmp_path)[-1]
    with pytest.raises(FrameError):
        read_frame(path)
    os.write(2, b"after\n")
    with libraw_quiet():
        os.write(2, b"hidden\n")
    os.write(2, b"restored\n")
    assert capfd.readouterr().err == "after\nrestored\n"
