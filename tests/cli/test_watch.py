"""``paperstrain watch``: a folder written frame by frame while it runs gives analyze's files.

A thread plays the camera: it writes the demo's frames into the folder at a set rate, some
in two parts (a growing file), some under a temporary name renamed at the end, one damaged
file, and one file late and out of name order; ``watch`` follows the folder meanwhile, and
its results folder is compared byte for byte with ``analyze`` of the folder afterwards.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._plates as sp
from _frames import write_tiffs
from napari_paperstrain.cli import main
from napari_paperstrain.cli._watch import LIVE_COLUMNS
from napari_paperstrain.engine import synth


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=7)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("demo"))


def _roi(seq) -> str:
    return ",".join(f"{v:.2f}" for v in seq.corners.ravel())


def _write(path: Path, data: bytes, how: str) -> None:
    """``data`` into ``path`` as a camera or a copy does: in two parts, or renamed."""
    if how == "rename":
        tmp = path.with_name(path.name + ".part")
        tmp.write_bytes(data)
        os.rename(tmp, path)
        return
    with open(path, "wb") as fh:  # a growing file: the follower must wait for the rest
        fh.write(data[: len(data) // 3])
        fh.flush()
        time.sleep(0.3)
        fh.write(data[len(data) // 3 :])


def _camera(src: Path, folder: Path, order: list[str], rate_s: float, damaged: str | None):
    def play() -> None:
        for k, name in enumerate(order):
            _write(folder / name, (src / name).read_bytes(), ("parts", "rename")[k % 2])
            if damaged is not None and k == 2:
                (folder / damaged).write_bytes(b"II*\x00" + b"\x17" * 900)  # a broken TIFF
            time.sleep(rate_s)

    thread = threading.Thread(target=play, daemon=True)
    thread.start()
    return thread


def _same_files(a: Path, b: Path) -> list[str]:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir() if p.name != "live.csv")
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    return names


@pytest.mark.slow  # about 8 s: two runs over 7 demo frames
@pytest.mark.parametrize("late", [False, True])
def test_watch_gives_analyzes_files(demo, tmp_path, capsys, late):
    seq, src = demo
    names = sorted((p.name for p in src.iterdir()), key=lambda n: int(n[4:-4]))
    order = list(names)
    if late:  # IMG_4 comes after IMG_5 and IMG_6 were tracked
        order.remove("IMG_4.tif")
        order.insert(5, "IMG_4.tif")
    folder = tmp_path / "camera"
    folder.mkdir()
    damaged = "IMG_35.tif"  # between IMG_3 and IMG_4 by name: left out, with a warning
    camera = _camera(src, folder, order, 0.25, damaged)
    out = tmp_path / "watch"
    args = ["watch", str(folder), "--roi", _roi(seq), "--out", str(out), "--quiet"]
    assert main([*args, "--idle-timeout", "2"]) == 0
    camera.join()
    captured = capsys.readouterr()
    assert captured.err.count("IMG_35.tif") == 1  # one warning for the damaged file
    assert ("tracked again in file order" in captured.err) == late
    (folder / damaged).unlink()  # analyze refuses it; the rest is the same folder
    ref = tmp_path / "analyze"
    assert main(["analyze", str(folder), "--roi", _roi(seq), "--out", str(ref), "--quiet"]) == 0
    files = _same_files(ref, out)
    assert {"markers.csv", "strain.csv", "summary.json", "fields.npz"} <= set(files)
    with open(out / "live.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == LIVE_COLUMNS
    # One line per frame tracked live, in the order taken (the late one left out of it).
    live_order = [n for n in order if not (late and n == "IMG_4.tif")]
    assert [r["file"] for r in rows] == live_order
    with open(out / "strain.csv", newline="") as fh:
        final = {r["file"]: r for r in csv.DictReader(fh)}
    # Each live mean strain is the final one of its frame: the same positions, measured
    # against frame 0 (the CSVs' 9 digits leave 1e-9). Tracked live without the late
    # frame, the positions differ by a hair (2e-9 measured).
    tol = 1e-7 if late else 1e-9
    for row in rows:
        for col in ("mean_strain_x", "mean_strain_y"):
            assert float(row[col]) == pytest.approx(float(final[row["file"]][col]), abs=tol)
    sy = np.array([float(r["mean_strain_y"]) for r in rows])
    truth = {n: t for n, t in zip(names, seq.true_strain_y, strict=True)}
    assert np.abs(sy - [truth[r["file"]] for r in rows]).max() < 20e-6


def test_watch_fails_on_a_file_as_folder(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    args = ["watch", str(tmp_path / "f"), "--out", str(tmp_path / "o"), "--idle-timeout", "1"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file" in err


def test_watch_no_frame_is_one_line(tmp_path, capsys):
    args = ["watch", str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--idle-timeout",
            "0.3", "--roi", "10,10,10,50,50,50,50,10"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "no frame arrived" in err[-1] and "camera writes into this folder" in err[-1]


@pytest.mark.slow  # about 10 s: plates, a machine log, two runs over 8 frames
def test_watch_with_a_growing_machine_log(tmp_path, capsys):
    # The generated rig of test_cli_machine: two plates, a drifting camera, a log whose
    # clock runs DT ahead of the images; here log and frames are written as the test runs.
    dt, interval, start, stiffness = 1.37, 1.0, 3.0, 900.0
    t = np.arange(8) * interval
    speed = 0.0125
    seq = sp.rig_sequence(speed * np.maximum(t + dt - start, 0.0) / 7.0)
    folder, log = tmp_path / "camera", tmp_path / "machine.csv"
    folder.mkdir()
    mt = np.arange(0.0, 12.0, 0.02)
    cross = speed * np.maximum(mt - start, 0.0)
    rows = [f"{a:.2f},{stiffness * c:.5f},{c:.6f}\n" for a, c in zip(mt, cross, strict=True)]
    text = "Time [s],Force [N],Crosshead [mm]\n" + "".join(rows)
    head = len(text) - len("".join(rows))
    log.write_text(text[:head])

    def play() -> None:
        done = head
        for i, frame in enumerate(seq.frames):
            # The machine has logged up to this frame's time, and half a row more.
            upto = int(np.searchsorted(mt, t[i] + dt + 0.5))
            end = head + len("".join(rows[:upto])) + 5
            with open(log, "a") as fh:
                fh.write(text[done:end])
            done = end
            data = np.round(frame * 65535).astype(np.uint16)
            tifffile.imwrite(folder / f"IMG_{i:03d}.tif.tmp", data)
            os.rename(folder / f"IMG_{i:03d}.tif.tmp", folder / f"IMG_{i:03d}.tif")
            time.sleep(0.3)
        with open(log, "a") as fh:
            fh.write(text[done:])

    def box(region) -> str:
        return ",".join(f"{v:.1f}" for v in region)

    flags = [
        "--roi", _roi(seq), "--res", str(seq.spec.res_px_per_mm), "--dot-mm",
        str(seq.spec.dot_mm), "--quiet", "--fixed-plate", box(seq.fixed_region),
        "--moving-plate", box(seq.moving_region), "--plate-pattern", "3,7",
        "--machine-log", str(log), "--frame-interval", str(interval), "--time-shift", str(dt),
        "--width-mm", "15",
    ]  # fmt: skip
    camera = threading.Thread(target=play, daemon=True)
    camera.start()
    out, ref = tmp_path / "watch", tmp_path / "analyze"
    assert main(["watch", str(folder), *flags, "--out", str(out), "--idle-timeout", "2"]) == 0
    camera.join()
    assert main(["analyze", str(folder), *flags, "--out", str(ref)]) == 0
    files = _same_files(ref, out)
    assert {"plates.npz", "sync.json", "tensile.json", "force_strain.png"} <= set(files)
    with open(out / "live.csv", newline="") as fh:
        live = list(csv.DictReader(fh))
    assert len(live) == 8
    # The live force is the log's at each frame's time + dt: 900 N/mm x the jaw's travel,
    # within the log's 0.02 s sampling (measured: 0.002 N); the camera's motion is not
    # removed live, so the live strains are only close to the final ones.
    force = np.array([float(r["force_n"]) for r in live])
    np.testing.assert_allclose(force, stiffness * seq.jaw_mm, atol=0.05)
    capsys.readouterr()


@pytest.mark.slow  # about 10 s: a process of its own, then analyze
def test_ctrl_c_stops_the_watch_and_writes_the_results(demo, tmp_path):
    seq, src = demo
    folder, out = tmp_path / "camera", tmp_path / "watch"
    folder.mkdir()
    names = sorted((p.name for p in src.iterdir()), key=lambda n: int(n[4:-4]))[:4]
    for name in names:
        (folder / name).write_bytes((src / name).read_bytes())
    code = "import sys; from napari_paperstrain.cli import main; sys.exit(main(sys.argv[1:]))"
    args = [sys.executable, "-c", code, "watch", str(folder), "--roi", _roi(seq)]
    proc = subprocess.Popen([*args, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    live = out / "live.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # every frame's line written: the watch waits
        if live.exists() and live.read_text().count("\n") == 1 + len(names):
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "stopping" in stderr and "stopped (Ctrl-C) after 4 frames" in stderr
    ref = tmp_path / "analyze"
    assert main(["analyze", str(folder), "--roi", _roi(seq), "--out", str(ref), "--quiet"]) == 0
    _same_files(ref, out)
