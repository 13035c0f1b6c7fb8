"""Frame sequences: natural order, folder listing, lazy reading one frame at a time."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import napari_paperstrain.engine.io._frames as frames
from _frames import assert_one_line
from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import (
    FrameSequence,
    list_frames,
    natural_sort_key,
    open_sequence,
    read_frame,
)

RNG_SEED = 20240611


def _rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


# ------------------------------------------------------------------------------ ordering


def test_natural_sort_key():
    names = ["IMG_10.CR2", "img_9.cr2", "IMG_1.CR2", "IMG_0002.CR2", "IMG_2.CR2", "b", "A"]
    ordered = sorted(names, key=natural_sort_key)
    assert ordered == [
        "A",
        "b",
        "IMG_1.CR2",
        "IMG_0002.CR2",
        "IMG_2.CR2",
        "img_9.cr2",
        "IMG_10.CR2",
    ]
    assert natural_sort_key("IMG_0002.CR2") != natural_sort_key("IMG_2.CR2")
    assert natural_sort_key("x²1.png") < natural_sort_key("x²2.png")  # non-ASCII digit: text


def test_folder_listing_natural_order_skips_hidden_sidecars_and_subfolders(tmp_path):
    for name in (
        "IMG_10.png",
        "IMG_2.png",
        "img_9.PNG",
        "IMG_1.png",
        ".IMG_0.png",
        "._IMG_1.png",
        "IMG_1.xmp",
        "IMG_2.png.json",
        "notes.txt",
        "Thumbs.db",
    ):
        (tmp_path / name).write_bytes(b"not read")
    (tmp_path / "IMG_3.png").mkdir()
    names = [p.name for p in list_frames(tmp_path)]
    assert names == ["IMG_1.png", "IMG_2.png", "img_9.PNG", "IMG_10.png"]
    assert [p.name for p in list_frames([str(tmp_path)])] == names  # a folder in a list
    given_order = [tmp_path / "IMG_10.png", tmp_path / "IMG_1.png"]
    assert list_frames(given_order) == given_order
    assert list_frames(str(tmp_path / "IMG_2.png")) == [tmp_path / "IMG_2.png"]


# ---------------------------------------------------------------------------- sequences


def _write_pngs(folder: Path, count: int, shape: tuple[int, int] = (6, 8)) -> list[Path]:
    paths = []
    for k in range(count):
        arr = np.zeros(shape, np.uint8)
        arr.flat[k % arr.size] = 255  # frames differ, so cached vs re-read is visible
        paths.append(folder / f"frame_{k}.png")
        iio.imwrite(paths[-1], arr)
    return paths


def test_sequence_is_lazy_and_caches_one_frame(tmp_path, monkeypatch):
    paths = _write_pngs(tmp_path, 50)
    calls: list[Path] = []
    real_read = frames.read_frame

    def spy(path, raw_route="linear"):
        calls.append(Path(path))
        return real_read(path, raw_route)

    monkeypatch.setattr(frames, "read_frame", spy)
    seq = open_sequence(tmp_path)
    assert len(seq) == 50 and seq.paths == tuple(paths)
    assert "50 frames" in repr(seq) and "unknown" in repr(seq)
    assert calls == []  # nothing read at construction, len, paths or repr

    assert seq.frame_shape == (6, 8)
    assert calls == [paths[0]]
    assert seq[0][0, 0] == 1.0  # frame 0 served from the cache
    assert calls == [paths[0]]
    frame = seq[-1]
    assert frame.flat[49 % 48] == 1.0 and frame.sum() == 1.0
    assert calls == [paths[0], paths[49]]
    seq[-1]
    assert len(calls) == 2
    seq[0]  # only the last frame is kept: frame 0 must be read again
    assert calls[-1] == paths[0] and len(calls) == 3
    with pytest.raises(ValueError, match="read-only"):
        seq[0][0, 0] = 0.5
    assert len(list(seq)) == 50


def test_sequence_of_unreadable_files_fails_only_when_read(tmp_path):
    for k in range(50):
        (tmp_path / f"junk_{k}.png").write_text("not an image")
    seq = open_sequence(tmp_path)  # no file is opened yet
    assert len(seq) == 50
    with pytest.raises(FrameError, match=r"junk_0\.png"):
        seq[0]


def test_sequence_indexing_and_slices(tmp_path):
    paths = _write_pngs(tmp_path, 5)
    seq = FrameSequence(paths)
    assert np.array_equal(seq[-2], seq[3])
    with pytest.raises(IndexError):
        seq[5]
    with pytest.raises(IndexError):
        seq[-6]
    part = seq[1:4]
    assert isinstance(part, FrameSequence) and part.paths == tuple(paths[1:4])
    assert part.frame_shape == (6, 8)
    assert np.array_equal(part[0], read_frame(paths[1]))
    assert seq[::-1].paths == tuple(reversed(paths))
    assert len(seq[5:]) == 0 and "0 frames" in repr(seq[5:])
    with pytest.raises(FrameError, match="empty"):
        _ = FrameSequence([]).frame_shape
    assert seq[np.int64(2)].shape == (6, 8)


def test_sequence_of_mixed_frame_sizes_fails_on_the_odd_frame(tmp_path):
    paths = _write_pngs(tmp_path, 3)
    odd = tmp_path / "frame_1.png"
    iio.imwrite(odd, _rng().integers(0, 256, (7, 8), dtype=np.uint8))
    seq = open_sequence(paths)
    with pytest.raises(FrameError) as exc:
        seq[1]  # read before frame 0: frame 0 is still the reference
    assert_one_line(exc, "frame_1.png")
    assert "7 x 8" in str(exc.value) and "frame_0.png is 6 x 8" in str(exc.value)
    assert seq[2].shape == (6, 8)
