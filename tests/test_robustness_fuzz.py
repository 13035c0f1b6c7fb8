"""Property tests on damaged *real* files: the documented error, never another exception.

The fuzz tests beside each reader (tests/engine/io/test_frames.py, tests/project/test_project.py,
tests/engine/io/test_machine.py) damage small files the tests write themselves. These
start from what users really have: camera RAW files (whose parsers, in LibRaw, are the
most fragile code we call), real testing-machine exports, and a saved project, damaged
byte by byte. The readers must return a valid result or raise their own one-line error
(FrameError, MachineError, ProjectError).
"""

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _frames import write_tiffs
from _fuzz import load_or_project_error, read_or_frame_error, read_or_machine_error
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
