"""A machine log whose time runs backwards, repeats with other values, or whose channel
name two columns share is refused with the row or the column; ``segment`` keeps one run."""

from __future__ import annotations

import numpy as np
import pytest

from napari_paperstrain.engine import MachineError
from napari_paperstrain.engine.io import read_machine_log

HEAD = "Time [s],Force [N],Crosshead [mm]\n"


def _write(path, rows):
    path.write_text(HEAD + "\n".join(",".join(f"{v:g}" for v in r) for r in rows) + "\n")
    return path


def _two_runs(path):
    # A first run of 300 rows (6 s), then the clock reset and the real test of 500 rows.
    first = [(0.02 * i, 3.0 * i, 0.001 * i) for i in range(300)]
    second = [(0.02 * i, 7.0 * i, 0.002 * i) for i in range(500)]
    return _write(path, first + second)


def test_time_that_runs_backwards_is_refused_with_its_row(tmp_path):
    path = _two_runs(tmp_path / "log.csv")
    with pytest.raises(MachineError) as exc:
        read_machine_log(path)
    msg = str(exc.value)
    assert "runs backwards at data row 301 (0 s after 5.98 s)" in msg
    assert "--log-segment" in msg and "\n" not in msg


@pytest.mark.parametrize(("segment", "rows", "force_per_row"), [("first", 300, 3.0),
                                                                ("last", 500, 7.0)])  # fmt: skip
def test_a_segment_keeps_one_run(tmp_path, segment, rows, force_per_row):
    log = read_machine_log(_two_runs(tmp_path / "log.csv"), segment=segment)
    assert len(log) == rows and np.all(np.diff(log.time_s) > 0)
    np.testing.assert_allclose(log.force_n, force_per_row * np.arange(rows))


def test_repeated_time_with_other_values_is_refused_but_an_exact_repeat_is_kept(tmp_path):
    rows = [(0.0, 0.0, 0.0), (0.1, 1.0, 0.01), (0.1, 1.5, 0.01), (0.2, 2.0, 0.02)]
    with pytest.raises(MachineError, match=r"data rows 2 and 3 have the same time 0.1 s but "
                                           r"force 1 and 1.5"):  # fmt: skip
        read_machine_log(_write(tmp_path / "a.csv", rows))
    rows[2] = rows[1]
    assert len(read_machine_log(_write(tmp_path / "b.csv", rows))) == 4


def test_two_columns_of_one_name_are_refused_unless_named_by_index(tmp_path):
    path = tmp_path / "twins.csv"
    lines = [f"{0.1 * i:g},{i:g},{0.01 * i:g},{2 * i:g}" for i in range(20)]
    path.write_text("Time [s],Force [N],Crosshead [mm],Force [N]\n" + "\n".join(lines))
    with pytest.raises(MachineError, match=r"2 columns are named 'Force' \(fields 2, 4\)"):
        read_machine_log(path)
    log = read_machine_log(path, force=3)  # the second one, by 0-based index
    np.testing.assert_allclose(log.force_n, 2 * np.arange(20))
    # Two columns of one name and the same values: nothing to choose between.
    lines = [f"{0.1 * i:g},{i:g},{0.01 * i:g},{i:g}" for i in range(20)]
    path.write_text("Time [s],Force [N],Crosshead [mm],Force [N]\n" + "\n".join(lines))
    assert len(read_machine_log(path)) == 20


def test_the_real_exports_run_forwards(shared_data):
    # Every real export of the shared data reads as it is (the random-values layout file
    # aside: test_machine.py).
    folder = shared_data / "testing_machine"
    for name in ("instron_steel/am1.csv", "zwick_mts_instron/example_zwick_testxpert_film.csv",
                 "zwick_mts_instron/example4_mts793.csv",
                 "zwick_mts_instron/example2_instron8852_dataLogger.csv"):  # fmt: skip
        log = read_machine_log(folder / name)
        assert len(log) > 500 and np.all(np.diff(log.time_s) > 0), name
