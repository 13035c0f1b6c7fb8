"""The order of a folder's frames: capture time where the files carry one, names as numbers,
or the user's own list."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import list_frames, natural_sort_key, read_frame_list


def _jpeg(path: Path, stamp: str | None, subsec: str = "00") -> Path:
    """A tiny JPEG whose EXIF holds DateTimeOriginal and SubSecTimeOriginal (or no time)."""
    from PIL import Image

    exif = Image.Exif()
    if stamp is not None:
        ifd = exif.get_ifd(0x8769)
        ifd[36867], ifd[37521] = stamp, subsec
    Image.fromarray(np.full((8, 8), 100, np.uint8)).save(path, exif=exif)
    return path


def test_a_rolled_over_counter_is_ordered_by_capture_time_with_a_warning(tmp_path):
    # The camera's counter runs IMG_9997 .. IMG_9999, then IMG_0001 .. IMG_0003, a frame
    # every half second: by name IMG_0001 would be frame 0.
    numbers = (9997, 9998, 9999, 1, 2, 3)
    for k, n in enumerate(numbers):
        _jpeg(tmp_path / f"IMG_{n:04d}.JPG", f"2024:03:01 10:00:{k // 2:02d}", f"{k % 2 * 5}0")
    notes: list[str] = []
    names = [p.name for p in list_frames(tmp_path, notes=notes)]
    assert names == [f"IMG_{n:04d}.JPG" for n in numbers]
    assert len(notes) == 1 and "\n" not in notes[0]
    assert "ordered by capture time (IMG_9997.JPG, IMG_9998.JPG" in notes[0]
    assert "not by name (IMG_0001.JPG, IMG_0002.JPG" in notes[0]
    assert "--frame-list" in notes[0]


def test_real_dslr_frames_renamed_across_a_rollover_follow_their_capture_times(
    shared_data, tmp_path
):
    # Real JPEGs of a tensile test (EXIF DateTimeOriginal + SubSecTimeOriginal), linked under
    # names whose counter rolls over after the first one.
    folder = shared_data / "tensile" / "gfrp_canon_dslr"
    for real, name in (
        ("IMG_0010", "IMG_9999"),
        ("IMG_0060", "IMG_0001"),
        ("IMG_0114", "IMG_0002"),
    ):
        (tmp_path / f"{name}.JPG").symlink_to(folder / f"{real}.JPG")
    notes: list[str] = []
    order = list_frames(tmp_path, notes=notes)
    assert [p.resolve().name for p in order] == ["IMG_0010.JPG", "IMG_0060.JPG", "IMG_0114.JPG"]
    assert len(notes) == 1


def test_names_and_times_that_agree_or_no_times_give_the_name_order_silently(tmp_path):
    for k in range(4):
        _jpeg(tmp_path / f"a{k + 1}.jpg", f"2024:03:01 10:00:0{k}")
    # Equal whole-second times keep the names' order.
    for k in range(3):
        _jpeg(tmp_path / f"b{k + 1}.jpg", "2024:03:01 10:00:09")
    _jpeg(tmp_path / "c1.jpg", None)  # one file without a time: the names decide
    notes: list[str] = []
    names = [p.name for p in list_frames(tmp_path, notes=notes)]
    assert names == [
        "a1.jpg",
        "a2.jpg",
        "a3.jpg",
        "a4.jpg",
        "b1.jpg",
        "b2.jpg",
        "b3.jpg",
        "c1.jpg",
    ]
    assert notes == []
    (tmp_path / "c1.jpg").unlink()
    assert [p.name for p in list_frames(tmp_path, notes=notes)][:4] == names[:4]
    assert notes == []


def test_decimal_numbers_in_names_sort_as_numbers(tmp_path):
    seconds = ("0.25", "0.5", "0.75", "1", "1.25", "1.5", "10", "2")
    for s in seconds:
        _jpeg(tmp_path / f"t_{s}s.jpg", None)
    names = [p.name for p in list_frames(tmp_path)]
    assert names == [f"t_{s}s.jpg" for s in sorted(seconds, key=float)]
    # The integer case is unchanged, and a 5000-digit number is a number, not an error.
    assert sorted(["IMG_10", "IMG_9"], key=natural_sort_key) == ["IMG_9", "IMG_10"]
    assert natural_sort_key("f" + "9" * 5000) > natural_sort_key("f" + "9" * 4999)


def test_a_frame_list_gives_the_order_and_bad_lists_one_line(tmp_path):
    for n in (1, 2, 3):
        _jpeg(tmp_path / f"IMG_{n}.jpg", None)
    lst = tmp_path / "order.txt"
    lst.write_text("# my order\nIMG_3.jpg\n\nIMG_1.jpg\n  IMG_2.jpg  \n", encoding="utf-8")
    assert [p.name for p in read_frame_list(lst)] == ["IMG_3.jpg", "IMG_1.jpg", "IMG_2.jpg"]
    for text, match in (
        ("IMG_1.jpg\nIMG_4.jpg\n", r"order\.txt line 2: IMG_4\.jpg is not a file"),
        ("IMG_1.jpg\n./IMG_1.jpg\n", r"line 2: \./IMG_1\.jpg is listed twice \(line 1\)"),
        ("# nothing\n", "names no frame file"),
    ):
        lst.write_text(text, encoding="utf-8")
        with pytest.raises(FrameError, match=match):
            read_frame_list(lst)
    with pytest.raises(FrameError, match=r"frame list .*missing\.txt: cannot be read"):
        read_frame_list(tmp_path / "missing.txt")
