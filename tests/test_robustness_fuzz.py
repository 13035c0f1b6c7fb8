"""Property tests on damaged *real* files: the documented error, never another exception.

The fuzz tests beside each reader (tests/engine/io/test_frames.py, tests/project/test_project.py,
tests/engine/io/test_machine.py) damage small files the tests write themselves. These
start from what users really have: camera RAW files (whose parsers, in LibRaw, are the
most fragile code we call), real testing-machine exports, and a saved project, damaged
byte by byte. The readers must return a valid result or raise their own one-line error
(FrameError, MachineError, ProjectError).
"""

import copy
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _frames import write_tiffs
from _fuzz import (
    damage_at,
    json_values,
    load_or_project_error,
    locations,
    read_or_frame_error,
    read_or_machine_error,
)
from napari_paperstrain.engine import Parameters, synth
from napari_paperstrain.project import new_project, save_project

# Below the ``shared_data`` fixture's folder: only the tests on real files use it (and
# skip without it); the project test writes its own file.
RAW = Path("raw")
MACHINE = Path("testing_machine")


def _seeds(paths: list[Path], head_lines: int | None = None) -> list[tuple[str, bytes]]:
    out = []
    for p in paths:
        data = p.read_bytes()
        if head_lines is not None:
            # The header and the first rows hold everything a parser decides on.
            data = b"".join(data.splitlines(keepends=True)[:head_lines])
        out.append((p.suffix, data))
    return out


def _raw_seeds(shared_data: Path) -> list[tuple[str, bytes]]:
    """The real RAW files; a missing one fails the test."""
    raw = shared_data / RAW
    files = [raw / "RAW_KODAK_DC50.KDC", raw / "RAW_CANON_D30_SRGB.CRW"]
    for path in files:
        assert path.is_file(), f"{path} is missing from the shared data"
    broken = raw / "broken"
    assert broken.is_dir(), f"{broken} is missing from the shared data"
    return _seeds(files) + _seeds(sorted(broken.iterdir()))


def _machine_seeds(shared_data: Path) -> list[tuple[str, bytes]]:
    """The heads of the real machine exports; none found fails the test."""
    folder = shared_data / MACHINE
    assert folder.is_dir(), f"{folder} is missing from the shared data"
    paths = [p for p in sorted(folder.rglob("*")) if p.suffix.lower() in (".csv", ".txt")]
    assert paths, f"no .csv or .txt machine export in {folder}"
    return _seeds(paths, 80)


@st.composite
def damaged(draw: st.DrawFn, seeds: list[tuple[str, bytes]], header: int) -> tuple[str, bytes]:
    """A seed file truncated, with bytes of its first ``header`` bytes changed, or with
    a block overwritten by random bytes."""
    suffix, original = draw(st.sampled_from(seeds))
    data = bytearray(original)
    how = draw(st.sampled_from(["truncated", "header", "block"]))
    if how == "truncated":
        return suffix, bytes(data[: draw(st.integers(0, len(data) - 1))])
    if how == "header":
        index = st.integers(0, min(len(data), header) - 1)
        for i, value in draw(
            st.lists(st.tuples(index, st.integers(0, 255)), min_size=1, max_size=8)
        ):
            data[i] = value
        return suffix, bytes(data)
    start = draw(st.integers(0, len(data) - 1))
    block = draw(st.binary(min_size=1, max_size=64))
    data[start : start + len(block)] = block
    return suffix, bytes(data)


def test_damaged_real_raw_files_give_a_frame_or_frame_error(shared_data):
    # The seeds come from the shared_data fixture: Hypothesis runs inside the test.
    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(case=damaged(_raw_seeds(shared_data), header=4096))
    def check(case):
        suffix, data = case
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / f"IMG_0001{suffix}"
            path.write_bytes(data)
            read_or_frame_error(path)

    check()


@st.composite
def damaged_exports(draw: st.DrawFn, seeds: list[tuple[str, bytes]]) -> bytes:
    """A real export's head, damaged as files are: bytes, a dropped column, text in a row."""
    _, data = draw(damaged(seeds, header=4096))
    lines = data.splitlines(keepends=True)
    if not lines:
        return data
    edit = draw(st.sampled_from(["none", "drop_column", "text_row", "text_cell"]))
    sep = next((s for s in (b"\t", b";", b",") if s in data), b",")
    if edit == "drop_column":
        k = draw(st.integers(0, 5))
        lines = [sep.join(c for j, c in enumerate(line.split(sep)) if j != k) for line in lines]
    elif edit == "text_row":
        lines[draw(st.integers(0, len(lines) - 1))] = b"abc\tdef;ghi,1.2.3\n"
    elif edit == "text_cell":
        i = draw(st.integers(0, len(lines) - 1))
        cells = lines[i].split(sep)
        cells[draw(st.integers(0, len(cells) - 1))] = draw(st.sampled_from([b"n/a", b"--", b"x"]))
        lines[i] = sep.join(cells)
    return b"".join(lines)


def test_damaged_real_machine_exports_give_a_log_or_machine_error(shared_data):
    # The seeds come from the shared_data fixture: Hypothesis runs inside the test.
    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(data=damaged_exports(_machine_seeds(shared_data)))
    def check(data):
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "export.csv"
            path.write_bytes(data)
            log = read_or_machine_error(path)
            if log is not None:
                assert np.isfinite(log.time_s).all()

    check()


@pytest.fixture(scope="module")
def project_bytes(tmp_path_factory):
    """A saved project of two generated frames, and its folder."""
    seq = synth.demo_sequence(n_frames=2)
    where = tmp_path_factory.mktemp("project")
    write_tiffs(seq.frames, where / "frames")
    project = new_project(where / "frames", seq.corners, Parameters(), None, where / "p.json")
    path = save_project(project).path
    return path.read_bytes(), where


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_project_loader_on_byte_level_damage(project_bytes, data):
    original, where = project_bytes
    _, damaged_file = data.draw(damaged([(".json", original)], header=len(original)))
    target = where / "damaged.json"
    target.write_bytes(damaged_file)
    project = load_or_project_error(target)
    if project is not None:
        project.parameters(), project.corrections(), project.frame_paths()


# --- Frame folders: any names, any capture times, any order on disk. ---

_NAME_CHARS = st.sampled_from("abcIMG_t-. 0123456789")


def _tiny_jpeg(path: Path, stamp: str | None) -> None:
    from PIL import Image

    exif = Image.Exif()
    if stamp is not None:
        exif.get_ifd(0x8769)[36867] = stamp
    Image.fromarray(np.full((4, 4), 99, np.uint8)).save(path, exif=exif)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    stems=st.lists(st.text(_NAME_CHARS, min_size=1, max_size=12), min_size=1, max_size=7),
    seconds=st.lists(st.integers(0, 59), min_size=7, max_size=7),
    timed=st.booleans(),
)
def test_frame_folders_of_any_names_and_times_list_every_file_once(stems, seconds, timed):
    from napari_paperstrain.engine.io import list_frames, natural_sort_key

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        names = {}
        for stem, s in zip(stems, seconds, strict=False):
            name = f"{stem.strip() or 'x'}.jpg"
            if name.startswith(".") or name.casefold() in {n.casefold() for n in names}:
                continue
            names[name] = s
            _tiny_jpeg(folder / name, f"2024:03:01 10:00:{s:02d}" if timed else None)
        if not names:
            return
        notes: list[str] = []
        listed = [p.name for p in list_frames(folder, notes=notes)]
        assert sorted(listed) == sorted(names)  # every file, once
        by_name = sorted(names, key=lambda n: natural_sort_key(folder / n))
        if timed:  # by capture time, ties in name order
            assert listed == sorted(by_name, key=names.__getitem__)
        else:
            assert listed == by_name
        assert len(notes) == (listed != by_name) and all("\n" not in n for n in notes)
        assert [p.name for p in list_frames(folder)] == listed  # the same every time


# --- done.json: anything in it means "not current" or current, never a hang or a read
# outside the results folder. ---


@pytest.fixture(scope="module")
def results_folder(tmp_path_factory):
    """A project run once: its results folder's done.json, and the folder."""
    from napari_paperstrain.project import results_dir, run_project

    seq = synth.demo_sequence(n_frames=3)
    where = tmp_path_factory.mktemp("done")
    write_tiffs(seq.frames, where / "frames")
    params = Parameters(dot_mm=0.25)
    project = new_project(where / "frames", seq.corners, params, None, where / "p.json")
    path = save_project(project).path
    run_project(path)
    folder = results_dir(path)
    return json.loads((folder / "done.json").read_text()), folder


_DONE_KEYS = st.sampled_from(
    ["files", "sha256", "warnings", "frames", "markers", "nu0", "project_hash"]
) | st.text(max_size=6)
_DONE_VALUES = json_values(max_list=3, max_leaves=6) | st.sampled_from(
    ["../../../../../../dev/zero", "/dev/zero", "..", ".", "", "a/b", "/etc/hostname", "\0"]
)


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_done_json_of_any_content_is_read_inside_the_folder_only(
    results_folder, data, monkeypatch
):
    import napari_paperstrain.workflow._results_dir as results_dir_module
    from napari_paperstrain.workflow import read_done

    valid, folder = results_folder
    doc = copy.deepcopy(valid)
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(list(locations(doc))[1:] or [("files",)]))
        damage_at(data.draw, doc, where, valid, _DONE_VALUES, _DONE_KEYS)
    hashed: list[Path] = []
    real = results_dir_module._sha256
    monkeypatch.setattr(results_dir_module, "_sha256", lambda p: hashed.append(Path(p)) or real(p))
    original = (folder / "done.json").read_bytes()
    try:
        (folder / "done.json").write_text(json.dumps(doc))
        done = read_done(folder)
    finally:
        (folder / "done.json").write_bytes(original)
    assert done is None or isinstance(done, dict)
    assert all(p.parent == folder and p.is_file() and not p.is_symlink() for p in hashed)


# --- The machine-log parser on generated tables: separators, decimal commas, ragged rows,
# stray bytes, other encodings. ---


@st.composite
def machine_tables(draw: st.DrawFn) -> bytes:
    sep = draw(st.sampled_from([",", ";", "\t", " "]))
    comma = sep != "," and draw(st.booleans())
    header = sep.join(draw(st.permutations(["Time [s]", "Force [N]", "Crosshead [mm]"])))
    rows = []
    for i in range(draw(st.integers(0, 12))):
        cells = [f"{i * 0.5:g}", f"{i * 1.25:g}", f"{i * 0.1:g}"]
        cells = cells[: draw(st.integers(0, 3))] if draw(st.integers(0, 9)) == 0 else cells
        cells = [c.replace(".", ",") if comma else c for c in cells]
        rows.append(sep.join(cells))
    text = "\n".join([header, *rows]) + draw(st.sampled_from(["", "\n", "\r\n"]))
    encoding = draw(st.sampled_from(["utf-8", "utf-8-sig", "latin-1", "utf-16"]))
    data = bytearray(text.encode(encoding))
    for _ in range(draw(st.integers(0, 2))):  # a stray byte: NUL, a high byte, a CR
        at = draw(st.integers(0, len(data)))
        data[at:at] = draw(st.sampled_from([b"\0", b"\xff", b"\r", b"\x1a"]))
    return bytes(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(table=machine_tables())
def test_generated_machine_tables_give_a_log_or_machine_error(table):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        path.write_bytes(table)
        read_or_machine_error(path)
