"""Bad inputs at the command line: each gives one line naming the problem, or a flagged result.

The rows of docs/robustness.md that no other test covers. Every case runs
``cli.main([...])`` in-process and checks the exit status and stderr: one line, naming
the problem, never a traceback.
"""

import errno
import json
import os
import shutil

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._events as synth_events
from napari_paperstrain import cli
from napari_paperstrain.engine import synth
from napari_paperstrain.engine.io import numbering_gaps

BROKEN_RAW = ("CanonRaw.cr2", "CanonRaw.cr3", "CanonRaw.crw", "DNG.dng", "Nikon.nef")


def _roi(corners) -> str:
    return ",".join(f"{v:.2f}" for v in np.asarray(corners).ravel())


def _write_tiffs(folder, frames, names=None):
    folder.mkdir(parents=True, exist_ok=True)
    names = names or [f"IMG_{i + 1}.tif" for i in range(len(frames))]
    for name, frame in zip(names, frames, strict=True):
        tifffile.imwrite(folder / name, np.round(frame * 65535).astype(np.uint16))
    return folder


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=6)
    return seq, _write_tiffs(tmp_path_factory.mktemp("demo") / "frames", seq.frames)


def _fails(args, capsys, *fragments):
    """Run the CLI; assert exit status 2 and one stderr line holding every fragment."""
    assert cli.main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err
    return err


# ------------------------------------------------------------------------------ frames


@pytest.mark.parametrize("name", BROKEN_RAW)
def test_stripped_raw_as_the_first_frame(shared_data, tmp_path, capsys, name):
    src = shared_data / "raw" / "broken" / name
    args = ["analyze", str(src), "--roi", "10,10,10,90,90,90,90,10", "--out", str(tmp_path)]
    _fails(args, capsys, name)


@pytest.mark.parametrize("damage", ["truncated", "corrupt"])
def test_truncated_or_corrupt_raw(shared_data, tmp_path, capsys, damage):
    data = bytearray((shared_data / "raw" / "RAW_KODAK_DC50.KDC").read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 3]
    else:
        rng = np.random.default_rng(8)
        start = len(data) // 10  # keep the header, scramble the rest
        data[start:] = rng.integers(0, 256, len(data) - start, dtype=np.uint8).tobytes()
    path = tmp_path / f"{damage}.KDC"
    path.write_bytes(bytes(data))
    out = str(tmp_path / "out")
    args = ["analyze", str(path), "--roi", "10,10,10,90,90,90,90,10", "--out", out]
    _fails(args, capsys, path.name, "cannot be decoded", "re-copy it from the card")


def test_a_file_that_is_not_an_image(tmp_path, capsys):
    path = tmp_path / "notes.tif"
    path.write_text("frame 1: 12.5 N\n")
    _fails(
        ["analyze", str(path), "--roi", "1,2,1,9,9,9,9,2", "--out", str(tmp_path / "o")],
        capsys,
        "notes.tif",
        "not a readable image",
    )


def test_an_empty_folder(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    args = ["analyze", str(tmp_path / "empty"), "--roi", "1,2,1,9,9,9,9,2", "--out", str(tmp_path)]
    _fails(args, capsys, "holds no image or RAW files")


def test_a_sequence_mixing_sizes(demo, tmp_path, capsys):
    seq, _ = demo
    frames = list(seq.frames[:4])
    frames[2] = frames[2][:-10]
    folder = _write_tiffs(tmp_path / "mixed", frames)
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(tmp_path / "o")]
    _fails(args, capsys, "IMG_3.tif")


def test_a_sequence_mixing_raw_and_images(shared_data, demo, tmp_path, capsys):
    seq, _ = demo
    folder = _write_tiffs(tmp_path / "mixed", seq.frames[:2])
    shutil.copy(shared_data / "raw" / "RAW_KODAK_DC50.KDC", folder / "IMG_3.KDC")
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(tmp_path / "o")]
    _fails(args, capsys, "camera RAW", "ordinary image")


def test_a_missing_frame_in_the_middle_is_reported_and_tracked_across(demo, tmp_path, capsys):
    seq, _ = demo
    names = ["IMG_1.tif", "IMG_2.tif", "IMG_4.tif", "IMG_5.tif", "IMG_6.tif"]
    frames = [seq.frames[i] for i in (0, 1, 3, 4, 5)]
    folder = _write_tiffs(tmp_path / "gap", frames, names)
    out = tmp_path / "o"
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(out), "--quiet"]
    assert cli.main(args) == 0
    err = capsys.readouterr().err.strip()
    (gap,) = [line for line in err.splitlines() if "missing between" in line]
    assert "IMG_2.tif" in gap and "IMG_4.tif" in gap
    assert len(err.splitlines()) == 2 and "crossed by a fibre" in err  # the demo's fibres
    summary = json.loads((out / "summary.json").read_text())
    assert summary["markers_valid_last_frame"] == seq.spec.n_rows * seq.spec.n_cols
    with open(out / "strain.csv") as f:
        sy = [float(line.split(",")[3]) for line in list(f)[1:]]
    np.testing.assert_allclose(sy, seq.true_strain_y[[0, 1, 3, 4, 5]], atol=30e-6)


def test_an_unreadable_frame_in_the_middle(demo, tmp_path, capsys):
    seq, _ = demo
    folder = _write_tiffs(tmp_path / "bad", seq.frames[:5])
    (folder / "IMG_3.tif").write_bytes(b"II*\x00" + bytes(100))  # a TIFF header, no image
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(tmp_path / "o")]
    _fails(args, capsys, "IMG_3.tif")
    assert not (tmp_path / "o" / "summary.json").exists()  # no results from part of it


def test_numbering_gaps_follow_the_cameras_step(tmp_path):
    every_fifth = [tmp_path / f"DSC{n:05d}.NEF" for n in (5, 10, 15, 25, 30)]
    assert [(a.name, b.name, k) for a, b, k in numbering_gaps(every_fifth)] == [
        ("DSC00015.NEF", "DSC00025.NEF", 1)
    ]
    assert numbering_gaps([tmp_path / f"IMG_{n}.tif" for n in (1, 2, 3, 4)]) == []
    # No common pattern, or numbers not increasing: nothing to check.
    assert numbering_gaps([tmp_path / n for n in ("a1.tif", "b5.tif", "c9.tif")]) == []
    assert numbering_gaps([tmp_path / f"x{n}.tif" for n in (3, 1, 7)]) == []


# ------------------------------------------------------------------------------ ROI, dots


@pytest.mark.parametrize(
    ("roi", "message"),
    [
        ("100,50,100,150,100,250,100,300", "convex quadrilateral"),  # collinear corners
        ("100,50,100,50,300,300,300,300", "convex quadrilateral"),  # repeated corners
    ],
)
def test_a_degenerate_roi(demo, tmp_path, capsys, roi, message):
    _, folder = demo
    _fails(["analyze", str(folder), f"--roi={roi}", "--out", str(tmp_path)], capsys, message)


def test_too_few_dots_for_the_base(demo, tmp_path, capsys):
    seq, folder = demo
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--base-m", "6"]
    _fails([*args, "--out", str(tmp_path)], capsys, "too few", "--base-m")


def test_a_threshold_that_finds_nothing(demo, tmp_path, capsys):
    seq, folder = demo
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--threshold", "1e6"]
    _fails([*args, "--out", str(tmp_path)], capsys, "no dots were detected", "threshold")


@pytest.mark.parametrize("threshold", ["1e-6", "-1"])
def test_a_threshold_that_finds_everything_still_takes_the_dots(demo, tmp_path, threshold):
    # Every texture maximum passes such a threshold, but each node still takes the
    # nearest maximum, its own dot's, so the strains do not change.
    seq, folder = demo
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), f"--threshold={threshold}"]
    assert cli.main([*args, "--out", str(tmp_path), "--quiet"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["markers_found"] == seq.spec.n_rows * seq.spec.n_cols
    assert summary["markers_valid_last_frame"] == seq.spec.n_rows * seq.spec.n_cols
    with open(tmp_path / "strain.csv") as f:
        sy = [float(line.split(",")[3]) for line in list(f)[1:]]
    np.testing.assert_allclose(sy, seq.true_strain_y, atol=30e-6)


# ------------------------------------------------------------------------------ tracking


def test_a_tearing_sample_reports_the_break(tmp_path, capsys):
    seq = synth_events.tear_sequence(tear_frame=6, gap_px=9.0)
    folder = _write_tiffs(tmp_path / "tear", seq.frames)
    out = tmp_path / "o"
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(out), "--quiet"]
    assert cli.main(args) == 0
    out_text = capsys.readouterr().out
    assert "the sample broke" in out_text and "at frame 6: strains hold up to frame 5" in out_text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["break_frame"] == 6 and summary["last_valid_frame"] == 5


def test_a_clean_test_reports_no_break(demo, tmp_path, capsys):
    seq, folder = demo
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(tmp_path)]
    assert cli.main([*args, "--quiet"]) == 0
    assert "broke" not in capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["break_frame"] is None and summary["last_valid_frame"] == 5


# ------------------------------------------------------------------------------ saving


@pytest.mark.parametrize("failing", ["first", "middle", "last"])
def test_disk_full_while_writing_results_keeps_the_previous_ones(
    demo, tmp_path, capsys, monkeypatch, failing
):
    seq, folder = demo
    out = tmp_path / "o"
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(out)]
    assert cli.main([*args, "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = os.fsync
    calls = []
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real(fd)))
    assert cli.main([*args, "--quiet", "--pitch-mm", "1.01"]) == 0  # every file differs
    n = len(calls)
    assert n > 4
    assert cli.main([*args, "--quiet"]) == 0  # the first results again
    # The disk fills at the first file, halfway, or at the sync of the finished folder
    # (the last before it is renamed into place; the very last syncs the parent).
    fail_at = {"first": 1, "middle": n // 2, "last": n - 1}[failing]
    calls.clear()

    def full(fd):
        calls.append(fd)
        if len(calls) == fail_at:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(os, "fsync", full)
    capsys.readouterr()
    _fails([*args, "--pitch-mm", "1.01"], capsys, "No space left on device")
    # Every file is the previous run's, whole; no temporary file is left behind.
    assert [p.name for p in tmp_path.iterdir()] == ["o"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
