"""LiveFrames and LiveLog: files taken only when complete, in capture order, never a crash.

Small random frames (24 x 32 px): what is checked is which file is taken when, not what
the frames show.
"""

from __future__ import annotations

import fcntl
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import tifffile

from napari_paperstrain.workflow import LiveFrames, LiveLog

RNG = np.random.default_rng(7)


def _tiff(taken_s: float | None = None) -> tuple[bytes, np.ndarray]:
    data = RNG.integers(0, 65535, (24, 32), dtype=np.uint16)
    tags = []
    if taken_s is not None:  # EXIF DateTimeOriginal and SubSecTimeOriginal, in IFD0
        whole = time.strftime("%Y:%m:%d %H:%M:%S", time.gmtime(int(taken_s)))
        sub = f"{round((taken_s % 1) * 100):02d}"
        tags = [(36867, "s", 0, whole, True), (37521, "s", 0, sub, True)]
    path = Path(f"/tmp/_live_{os.getpid()}_{threading.get_ident()}.tif")
    tifffile.imwrite(path, data, extratags=tags)
    raw = path.read_bytes()
    path.unlink()
    return raw, data.astype(np.float32) / 65535


def _take(frames: LiveFrames, n: int, timeout: float = 20.0) -> list[np.ndarray]:
    """The next ``n`` frames; the follower is closed (and the test fails) after ``timeout``."""
    out = []
    timer = threading.Timer(timeout, frames.close)
    timer.start()
    try:
        for frame in frames.follow(len(frames.paths)):
            out.append(frame)
            if len(out) == n:
                break
    finally:
        timer.cancel()
    assert len(out) == n, f"only {len(out)} of {n} frames came in {timeout} s"
    return out


def test_a_growing_file_is_taken_once_complete(tmp_path):
    raw, truth = _tiff()
    frames = LiveFrames(tmp_path, settle_s=0.2, poll_s=0.02)
    try:
        with open(tmp_path / "IMG_1.tif", "wb") as fh:
            for k in range(0, len(raw), 300):  # a slow copy: a part every 0.1 s
                fh.write(raw[k : k + 300])
                fh.flush()
                time.sleep(0.1)
                assert not frames.paths  # not taken while it grows
        (frame,) = _take(frames, 1)
        np.testing.assert_allclose(frame, truth, atol=1e-7)  # read whole (float32 rounding)
        assert frames.warnings == []
    finally:
        frames.close()


def test_a_temporary_name_and_a_lock_hold_a_file_back(tmp_path):
    raw, _ = _tiff()
    frames = LiveFrames(tmp_path, settle_s=0.05, poll_s=0.02)
    try:
        (tmp_path / "IMG_2.tif.part").write_bytes(raw)
        with open(tmp_path / "IMG_1.tif", "wb") as fh:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
            fh.write(raw)
            fh.flush()
            time.sleep(0.4)
            assert len(frames) == 0  # the temporary name and the locked file: neither taken
        _take(frames, 1)  # the lock released
        os.rename(tmp_path / "IMG_2.tif.part", tmp_path / "IMG_2.tif")
        _take(frames, 1)
        assert [p.name for p in frames.paths] == ["IMG_1.tif", "IMG_2.tif"]
    finally:
        frames.close()


def test_files_complete_together_are_taken_by_capture_time(tmp_path):
    t0 = 1_700_000_000.0
    # A copy brought them at once, IMG_2 taken before IMG_1 by the camera's clock.
    for name, dt in (("IMG_1.tif", 2.5), ("IMG_2.tif", 1.25), ("IMG_3.tif", 3.0)):
        (tmp_path / name).write_bytes(_tiff(t0 + dt)[0])
    frames = LiveFrames(tmp_path, settle_s=0.1, poll_s=0.02)
    try:
        _take(frames, 3)
        assert [p.name for p in frames.paths] == ["IMG_2.tif", "IMG_1.tif", "IMG_3.tif"]
        assert frames.capture_time(1) - frames.capture_time(0) == pytest.approx(1.25)
        # The final results follow the names, as analyze does: not the order taken.
        assert [p.name for p in frames.final_paths] == [f"IMG_{i}.tif" for i in range(1, 4)]
    finally:
        frames.close()


def test_a_damaged_file_is_one_warning_and_a_late_one_is_kept_for_the_end(tmp_path):
    warned: list[str] = []
    frames = LiveFrames(tmp_path, settle_s=0.05, poll_s=0.02, unreadable_s=0.3,
                        on_warning=warned.append)  # fmt: skip
    try:
        (tmp_path / "IMG_1.tif").write_bytes(_tiff()[0])
        (tmp_path / "IMG_2.tif").write_bytes(b"II*\x00" + bytes(500))  # damaged for good
        (tmp_path / "IMG_4.tif").write_bytes(_tiff()[0])
        _take(frames, 2)
        time.sleep(0.6)  # long past unreadable_s: it is left out, once
        assert [p.name for p in frames.paths] == ["IMG_1.tif", "IMG_4.tif"]
        assert len(warned) == 1 and "IMG_2.tif" in warned[0] and "left out" in warned[0]
        (tmp_path / "IMG_3.tif").write_bytes(_tiff()[0])  # after IMG_4 was handed out
        deadline = time.monotonic() + 5
        while len(warned) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "IMG_3.tif" in warned[1] and "tracked again in file order" in warned[1]
        assert [p.name for p in frames.paths] == ["IMG_1.tif", "IMG_4.tif"]
        assert [p.name for p in frames.final_paths] == ["IMG_1.tif", "IMG_3.tif", "IMG_4.tif"]
    finally:
        frames.close()


def test_lag_is_reported_and_every_frame_still_comes(tmp_path):
    for i in range(6):  # six frames at once: faster than they are used
        (tmp_path / f"IMG_{i}.tif").write_bytes(_tiff()[0])
    frames = LiveFrames(tmp_path, settle_s=0.05, poll_s=0.02, idle_timeout_s=0.5)
    got, lags = [], []
    for frame in frames.follow(0):
        got.append(frame)
        lags.append(frames.lag())
        time.sleep(0.1)
    assert len(got) == 6 and frames.ended
    assert lags[0][0] == 5 and lags[0][1] > 0  # five waiting behind the first
    assert [n for n, _ in lags] == [5, 4, 3, 2, 1, 0]
    assert lags[3][1] >= 0.3  # the oldest waiting completed three uses (0.1 s each) ago
    assert lags[-1] == (0, 0.0)  # caught up
    assert frames.stop_reason.startswith("no new frame for 0.5 s")


def test_the_first_frame_waits_and_a_folder_without_frames_is_one_line(tmp_path):
    frames = LiveFrames(tmp_path / "new", idle_timeout_s=0.3, poll_s=0.02)
    with pytest.raises(ValueError, match=r"no frame arrived in .*new") as exc:
        frames[0]
    assert "\n" not in str(exc.value)
    frames.close()


def test_live_log_reads_complete_lines_as_the_export_grows(tmp_path):
    path = tmp_path / "machine.csv"
    log = LiveLog(path, min_interval_s=0.0)
    assert log.read() is None and "does not exist" in log.error
    path.write_text("Time [s],Force [N],Crosshead [mm]\n0.0,0.0,0.0\n0.5,5.0,0.1\n1.0,1")
    got = log.read()
    np.testing.assert_array_equal(got.time_s, [0.0, 0.5])  # the half row waits
    assert log.force(0.25, 0.0) == pytest.approx(2.5)
    assert np.isnan(log.force(0.9, 0.0))  # not in the log yet
    with open(path, "a") as fh:
        fh.write("0.0,0.2\n")
    assert log.force(0.9, 0.0) == pytest.approx(9.0)  # read again: the frame is newer
    assert log.force(0.4, 0.5) == pytest.approx(9.0)  # image time + shift
