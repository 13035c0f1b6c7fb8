"""Image times from EXIF, and the time shift between the images and the machine's log."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from napari_paperstrain.engine import SyncError
from napari_paperstrain.engine.io import read_machine_log
from napari_paperstrain.engine.rig import (
    find_time_shift,
    force_at,
    frame_times,
    image_times,
    read_image_time,
)

TRUE_DT = 1.37  # s: image time + dt = machine time
INTERVAL = 0.5  # s between frames


def _crosshead(t: np.ndarray) -> np.ndarray:
    """A test: held 8 s, 3 mm/min, then 6 mm/min from 30 s (mm): two speed changes."""
    v = 0.05
    return np.where(t < 8, 0.0, np.where(t < 30, v * (t - 8), v * 22 + 2 * v * (t - 30)))


def _force(t: np.ndarray) -> np.ndarray:
    return 40.0 * np.tanh(_crosshead(t) / 0.8)  # N: stiff at first, then levelling off


def _write_log(path: Path, rng: np.random.Generator) -> Path:
    """A plain CSV export at 100 Hz with sensor noise on crosshead and force."""
    t = np.arange(0.0, 60.0, 0.01)
    x = _crosshead(t) + rng.normal(scale=0.001, size=t.shape)
    f = _force(t) + rng.normal(scale=0.02, size=t.shape)
    rows = "\n".join(f"{a:.3f},{b:.5f},{c:.4f}" for a, b, c in zip(t, f, x, strict=True))
    path.write_text("Time [s],Force [N],Crosshead [mm]\n" + rows + "\n", encoding="utf-8")
    return path


def _images(rng: np.random.Generator, scale: float = 1.0, noise_mm: float = 0.003):
    """Image times (jittered by the camera) and the jaw travel the plates would show."""
    t = np.arange(0.0, 50.0, INTERVAL) + rng.normal(scale=0.005, size=100)
    jaw = scale * _crosshead(t + TRUE_DT) + 0.3 + rng.normal(scale=noise_mm, size=t.shape)
    return t, jaw


@pytest.mark.parametrize("seed", range(3))
def test_time_shift_from_a_machine_log_file(tmp_path, seed):
    rng = np.random.default_rng(seed)
    log = read_machine_log(_write_log(tmp_path / "log.csv", rng))
    t, jaw = _images(rng)
    res = find_time_shift(t, jaw, log.time_s, log.crosshead_mm)
    # The brief's requirement: within a tenth of the frame interval.
    assert abs(res.dt - TRUE_DT) < 0.1 * INTERVAL
    assert res.determined
    # Its uncertainty is finite, small, and covers the actual error (4 standard deviations).
    assert 0 < res.dt_uncertainty < 0.1 * INTERVAL
    assert abs(res.dt - TRUE_DT) < 4 * res.dt_uncertainty
    # The residual is the jaw's noise (0.003 mm), give or take a third.
    assert 0.002 < res.residual_rms_mm < 0.004
    assert res.n_used == 100 and res.offset_mm == pytest.approx(0.3, abs=0.01)
    # The force at each frame is the log's at the shifted time.
    force = force_at(t, res, log)
    np.testing.assert_allclose(force, _force(t + TRUE_DT), atol=0.2)


def test_jaw_travel_scaled_against_the_crosshead_needs_the_scale_fit():
    # A load frame's compliance makes the jaw travel 2 % less than the crosshead. Without
    # the scale the shift is biased (a slope error looks like a delay); with it, it is not.
    rng = np.random.default_rng(11)
    mt = np.arange(0.0, 60.0, 0.01)
    t, jaw = _images(rng, scale=0.98)
    biased = find_time_shift(t, jaw, mt, _crosshead(mt))
    fitted = find_time_shift(t, jaw, mt, _crosshead(mt), fit_scale=True)
    assert abs(biased.dt - TRUE_DT) > 0.2
    assert abs(fitted.dt - TRUE_DT) < 0.1 * INTERVAL
    assert fitted.scale == pytest.approx(0.98, abs=0.002)


def test_constant_speed_cannot_fix_the_shift():
    # At constant speed a delay is only an offset: the uncertainty must say so.
    rng = np.random.default_rng(3)
    mt = np.arange(-10.0, 70.0, 0.01)
    t = np.arange(0.0, 50.0, INTERVAL)
    jaw = 0.05 * (t + TRUE_DT) + rng.normal(scale=0.003, size=t.shape)
    res = find_time_shift(t, jaw, mt, 0.05 * mt, dt_range=(-5.0, 5.0))
    assert not res.dt_uncertainty < 5 * INTERVAL
    assert not res.determined and "one speed" in res.problem


def test_frame_interval_and_bad_input():
    np.testing.assert_allclose(frame_times(4, 0.25, 1.0), [1.0, 1.25, 1.5, 1.75])
    with pytest.raises(SyncError, match="frame interval -1 s is not positive"):
        frame_times(3, -1)
    with pytest.raises(SyncError, match="need 4 or more timed frames"):
        find_time_shift(np.arange(3.0), np.zeros(3), np.arange(10.0), np.arange(10.0))


def test_image_without_capture_time_names_the_remedy(tmp_path):
    from PIL import Image

    path = tmp_path / "plain.png"
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(path)
    with pytest.raises(SyncError, match=r"plain\.png: no EXIF capture time.*--frame-interval"):
        read_image_time(path)


def _real(shared_data: Path, *parts: str) -> Path:
    """A real file or folder of the shared data; a missing one fails the test."""
    path = shared_data.joinpath(*parts)
    assert path.exists(), f"{path} is missing from the shared data"
    return path


def _wall(t: float) -> dt.datetime:
    return dt.datetime.fromtimestamp(t, dt.UTC).replace(tzinfo=None)


def test_exif_times_of_the_real_dslr_jpegs_have_subseconds(shared_data):
    folder = _real(shared_data, "tensile", "gfrp_canon_dslr")
    paths = [_real(folder, f"IMG_{n:04d}.JPG") for n in (10, 60, 114)]
    first = read_image_time(paths[0])
    # DateTimeOriginal 2016:12:21 13:58:23 with SubSecTimeOriginal 13; the file's IFD0
    # DateTime, ten days later, must not be used.
    assert _wall(first.time_s) == dt.datetime(2016, 12, 21, 13, 58, 23, 130000)
    assert first.resolution_s == 0.01 and first.source == "exif"
    t = image_times(paths)
    np.testing.assert_allclose(t, [0.0, 465.23, 1250.71], atol=1e-6)


@pytest.mark.parametrize(
    ("parts", "wall", "resolution"),
    [
        (("raw", "RAW_CANON_D30_SRGB.CRW"), dt.datetime(2002, 11, 24, 15, 11, 22), 1.0),
        (("raw", "RAW_KODAK_DC50.KDC"), dt.datetime(1997, 4, 23, 8, 0, 47), 1.0),
        (("raw", "broken", "CanonRaw.cr2"), dt.datetime(2005, 8, 3, 18, 59, 18), 1.0),
        # The NEF writes SubSecTimeOriginal "00": hundredths, all zero.
        (("raw", "broken", "Nikon.nef"), dt.datetime(2004, 6, 9, 16, 2, 35), 0.01),
    ],
)
def test_capture_times_of_real_raw_files(shared_data, parts, wall, resolution):
    found = read_image_time(_real(shared_data, *parts))
    assert _wall(found.time_s) == wall
    assert found.resolution_s == resolution


def test_raw_without_a_date_asks_for_the_frame_interval(shared_data):
    path = _real(shared_data, "raw", "imageio_Blackmagic.dng")
    with pytest.raises(SyncError, match=r"imageio_Blackmagic\.dng: no EXIF capture time"):
        read_image_time(path)


def _jpeg(path: Path, stamp: str, subsec: str | None = None, offset: str | None = None) -> Path:
    """A tiny JPEG whose EXIF holds DateTimeOriginal (and sub-seconds, UTC offset)."""
    from PIL import Image

    exif = Image.Exif()
    ifd = exif.get_ifd(0x8769)
    ifd[36867] = stamp
    if subsec is not None:
        ifd[37521] = subsec
    if offset is not None:
        ifd[36881] = offset
    exif[306] = "2030:01:01 00:00:00"  # IFD0 DateTime, as an editor rewrites it: ignored
    Image.fromarray(np.zeros((8, 8), np.uint8)).save(path, exif=exif)
    return path


def test_sequence_times_from_exif_subseconds_and_offsets(tmp_path):
    from napari_paperstrain.engine.rig import sequence_times

    paths = [
        _jpeg(tmp_path / "a.jpg", "2024:03:01 10:00:59", "95", "+01:00"),
        # One frame 0.1 s later, across a minute, written in another zone (+00:00): with an
        # offset on every frame the times are compared in UTC.
        _jpeg(tmp_path / "b.jpg", "2024:03:01 09:01:00", "050", "+00:00"),
    ]
    t, source = sequence_times(paths)
    assert source == "exif"
    # Seconds since 1970 in float64 resolve 0.24 us: far below any camera's sub-seconds.
    np.testing.assert_allclose(t, [0.0, 0.1], atol=1e-6)
    assert read_image_time(paths[1]).resolution_s == 0.001
    # The frame interval, when given, is the user's word and wins.
    t, source = sequence_times(paths, 2.0)
    assert source == "interval" and t.tolist() == [0.0, 2.0]


def test_whole_second_exif_times_that_repeat_ask_for_the_interval(tmp_path):
    from napari_paperstrain.engine.rig import sequence_times

    paths = [_jpeg(tmp_path / f"{i}.jpg", "2024:03:01 10:00:00") for i in range(3)]
    with pytest.raises(SyncError, match=r"1\.jpg is not later .*--frame-interval"):
        sequence_times(paths)


def test_time_shift_against_the_real_zwick_log(shared_data):
    # Frames every second of the real film test (start, 0.675 mm/s, break at 386 s), the
    # jaw seeing 97 % of the crosshead with 5 um of noise, shifted by 1.37 s.
    film = ("testing_machine", "zwick_mts_instron", "example_zwick_testxpert_film.csv")
    log = read_machine_log(_real(shared_data, *film))
    rng = np.random.default_rng(4)
    t = np.arange(-3.0, 380.0, 1.0) + rng.normal(scale=0.005, size=383)
    jaw = 0.97 * np.interp(t + TRUE_DT, log.time_s, log.crosshead_mm) + 0.1
    jaw += rng.normal(scale=0.005, size=t.shape)
    res = find_time_shift(t, jaw, log.time_s, log.crosshead_mm, fit_scale=True)
    assert abs(res.dt - TRUE_DT) < 0.1 * 1.0  # measured 0.0009 s
    assert res.dt_uncertainty < 0.01 and res.scale == pytest.approx(0.97, abs=1e-3)
    assert res.determined and res.problem is None
    # The force at the frames is the film's: peak 86.5 N.
    assert np.nanmax(force_at(t, res, log)) == pytest.approx(86.5, abs=0.5)
