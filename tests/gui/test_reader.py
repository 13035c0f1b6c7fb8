"""The npe2 manifest and the reader: a folder of frames opens as ONE lazy dask stack."""

from __future__ import annotations

import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import dask.array as da
import numpy as np
import pytest
from npe2 import PluginManifest

from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import IMAGE_EXTENSIONS, RAW_EXTENSIONS, read_frame
from napari_paperstrain.gui import (
    EXTRA_FRAMES,
    FRAME_PATHS_KEY,
    CacheStats,
    PrefetchCache,
    cache_of,
    napari_get_reader,
)

pytestmark = pytest.mark.gui

REPO = Path(__file__).resolve().parents[2]


def test_manifest_reader_patterns_cover_every_frame_extension():
    assert (REPO / "src/napari_paperstrain/napari.yaml").resolve() == REPO / "napari.yaml"
    manifest = PluginManifest.from_file(REPO / "napari.yaml")
    assert manifest.name == "napari-paperstrain"
    (reader,) = manifest.contributions.readers
    assert reader.accepts_directories
    patterns = set(reader.filename_patterns)
    for ext in IMAGE_EXTENSIONS | RAW_EXTENSIONS:
        assert {f"*{ext}", f"*{ext.upper()}"} <= patterns, ext


def test_folder_opens_as_one_lazy_stack(demo, demo_folder, tmp_path):
    folder = tmp_path / "frames"
    shutil.copytree(demo_folder, folder)
    t0 = time.perf_counter()
    reader = napari_get_reader(str(folder))
    assert reader is not None
    ((data, kwargs, kind),) = reader(str(folder))
    seconds = time.perf_counter() - t0
    assert kind == "image"
    assert isinstance(data, da.Array)
    assert data.shape == (len(demo.frames), *demo.frames[0].shape)
    assert data.dtype == np.float32
    assert kwargs["metadata"][FRAME_PATHS_KEY][:2] == [
        str(folder / "IMG_1.tif"),
        str(folder / "IMG_2.tif"),
    ]
    lo, hi = kwargs["contrast_limits"]
    assert lo == demo.frames[0].min() and hi == demo.frames[0].max()
    # napari must not keep every frame it has shown (its dask cache would hold them).
    assert kwargs["cache"] is False
    # Proof that frames 1.. were not decoded at open: their files can go, frame 0 stays.
    for p in sorted(folder.glob("IMG_*.tif"))[1:]:
        if p.name != "IMG_5.tif":
            p.unlink()
    np.testing.assert_array_equal(data[0].compute(), demo.frames[0])
    np.testing.assert_array_equal(data[4].compute(), demo.frames[4])
    with pytest.raises(FrameError, match=r"IMG_2\.tif"):
        data[1].compute()
    print(f"reader opened {data.shape[0]} frames in {1e3 * seconds:.1f} ms")


def test_viewer_opens_folder_with_the_plugin(make_napari_viewer, demo, demo_folder):
    viewer = make_napari_viewer()
    layers = viewer.open(demo_folder, plugin="napari-paperstrain")
    assert len(layers) == 1 and len(viewer.layers) == 1
    layer = layers[0]
    assert isinstance(layer.data, da.Array)
    assert layer.data.shape[0] == len(demo.frames)
    viewer.dims.set_current_step(0, 7)
    np.testing.assert_array_equal(np.asarray(layer.data[7]), demo.frames[7])


def test_reader_declines_what_it_cannot_read(tmp_path):
    (tmp_path / "notes.txt").write_text("not a frame")
    assert napari_get_reader(str(tmp_path / "notes.txt")) is None
    empty = tmp_path / "empty"
    empty.mkdir()
    assert napari_get_reader(str(empty)) is None


def test_frame_of_another_size_fails_clearly(demo, tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "a1.tif", demo.frames[0])
    tifffile.imwrite(tmp_path / "a2.tif", demo.frames[1][:-10])
    ((data, _, _),) = napari_get_reader(str(tmp_path))(str(tmp_path))
    with pytest.raises(FrameError, match=r"a2.tif: frame is 410 x 360 px .* first frame a1.tif"):
        data[1].compute()


@pytest.mark.parametrize(
    "name", ["RAW_KODAK_DC50.KDC", "RAW_CANON_D30_SRGB.CRW", "imageio_Blackmagic.dng"]
)
def test_real_raw_sequence_opens_lazily(shared_data, tmp_path, name):
    source = shared_data / "raw" / name
    assert source.is_file(), f"{source} is missing from the shared data"
    copies = [tmp_path / f"frame_{i}{source.suffix}" for i in range(1, 7)]
    for copy in copies:
        shutil.copy(source, copy)
    reader = napari_get_reader(str(tmp_path))
    assert reader is not None
    ((data, kwargs, _),) = reader(str(tmp_path))
    # The route paperstrain analyze takes for the same files (balanced for these Bayer ones).
    expected = read_frame(source, "auto")
    assert isinstance(data, da.Array) and data.shape == (len(copies), *expected.shape)
    assert kwargs["contrast_limits"] == [float(expected.min()), float(expected.max())]
    assert 0.0 <= float(expected.min()) < float(expected.max()) <= 1.0
    # Only frame 0 was decoded at open: the other files can go until they are shown.
    copies[1].unlink()
    np.testing.assert_array_equal(data[0].compute(), expected)
    np.testing.assert_array_equal(data[5].compute(), expected)
    with pytest.raises(FrameError, match=rf"frame_2{source.suffix}"):
        data[1].compute()


def test_stepping_forward_serves_the_next_frame_decoded_ahead(
    make_napari_viewer, demo, demo_folder, qtbot
):
    viewer = make_napari_viewer()
    (layer,) = viewer.open(demo_folder, plugin="napari-paperstrain")
    cache = cache_of(layer.data)
    assert cache is not None and cache.prefetch
    for i in range(3, 8):
        viewer.dims.set_current_step(0, i)
        # While frame i is on screen, frame i + 1 is decoded in the background.
        qtbot.waitUntil(lambda i=i: cache.is_held(i + 1), timeout=10000)
        assert len(cache.held()) <= EXTRA_FRAMES
        before = cache.stats
        viewer.dims.set_current_step(0, i + 1)  # napari asks for frame i + 1: no decode
        after = cache.stats
        assert after.on_demand == before.on_demand
        assert after.served_kept + after.served_ahead > before.served_kept + before.served_ahead
    assert cache.stats.ahead >= 5
    np.testing.assert_array_equal(layer.data[8].compute(), demo.frames[8])
    # A frame jumped to is decoded by the caller, as without the prefetch.
    before = cache.stats.on_demand
    viewer.dims.set_current_step(0, 15)
    assert cache.stats.on_demand == before + 1


def test_frames_read_from_many_threads_at_once_are_the_right_ones(demo, demo_folder):
    paths = sorted(demo_folder.glob("IMG_*.tif"), key=lambda p: int(p.stem[4:]))
    cache = PrefetchCache(paths)
    order = [list(range(len(paths))), list(range(len(paths)))[::-1], [5, 6, 7, 5, 6, 7, 1]]
    with ThreadPoolExecutor(3) as pool:
        runs = list(pool.map(lambda idx: [(i, cache.get(i)) for i in idx], order))
    for run in runs:
        for i, frame in run:
            np.testing.assert_array_equal(frame, demo.frames[i])
    cache.wait_ahead()
    assert len(cache.held()) <= EXTRA_FRAMES
    # Without the prefetch nothing is decoded ahead.
    plain = PrefetchCache(paths, prefetch=False)
    np.testing.assert_array_equal(plain.get(3), demo.frames[3])
    plain.get(4)
    assert plain.stats == CacheStats(on_demand=2)
