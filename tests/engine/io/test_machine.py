"""Testing-machine exports: the real files parse into the right columns, units and metadata."""

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _fuzz import read_or_machine_error
from napari_paperstrain.engine import MachineError
from napari_paperstrain.engine.io import MachineLog, read_machine_log

MACHINE = Path("testing_machine")  # below the ``shared_data`` fixture's folder


def real(shared_data: Path, name: str) -> Path:
    """A real machine export; a missing one fails the test."""
    path = shared_data / MACHINE / name
    assert path.is_file(), f"real machine export {path} is missing from the shared data"
    return path


def write(tmp_path: Path, text: str, encoding: str = "utf-8", name: str = "log.csv") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode(encoding))
    return path


def test_zwick_testxpert_film_csv(shared_data):
    log = read_machine_log(real(shared_data, "zwick_mts_instron/example_zwick_testxpert_film.csv"))
    assert len(log) == 18876
    assert log.columns == {
        "time_s": "Prüfzeit",
        "force_n": "Standardkraft",
        "crosshead_mm": "Standardweg",
    }
    assert abs(np.nanmax(log.force_n) - 86.5) < 0.05
    assert log.units["Standardkraft"] == "N" and log.units["Prüfzeit"] == "s"
    assert log.metadata["width_mm"] == pytest.approx(11.4)
    assert log.metadata["thickness_mm"] == pytest.approx(0.2)
    assert log.metadata["test_speed_mm_min"] == pytest.approx(150.0)
    assert log.metadata["preload_n"] == pytest.approx(0.2)
    assert log.metadata["date"] == "20.02.2008"
    assert log.header["Dehnung bei Bruch"] == "309.236 %"
    assert set(log.channels) == {"Dehnung", "Traverse abs."}
    # Standardweg is the travel since the pre-load, Traverse abs. the absolute position.
    travel = log.channels["Traverse abs."] - log.channels["Traverse abs."][0]
    assert np.allclose(travel, log.crosshead_mm - log.crosshead_mm[0], atol=0.05)
    assert np.all(np.diff(log.time_s) > 0)


def test_instron_steel_am1_converts_kilonewtons(shared_data):
    log = read_machine_log(real(shared_data, "instron_steel/am1.csv"))
    assert len(log) == 9320
    assert log.columns == {"time_s": "Time", "force_n": "Force", "crosshead_mm": "Displacement"}
    assert log.units["Force"] == "kN"
    assert log.force_n[0] == pytest.approx(5.08)  # 0.00508 kN in the file
    assert np.nanmax(log.force_n) == pytest.approx(12167.45)
    assert log.time_s[-1] == pytest.approx(441.568)
    assert log.crosshead_mm[-1] == pytest.approx(26.49003)
    assert set(log.channels) == {"Tensile strain (Strain 2)", "Tensile stress"}


def test_mts793_german_decimal_comma_and_setpoint_skipped(shared_data):
    log = read_machine_log(real(shared_data, "zwick_mts_instron/example4_mts793.csv"))
    assert len(log) == 931
    # "Ch 1 Kraft Sollwert" is the set point, not the measured force.
    assert log.columns == {
        "time_s": "Laufzeit",
        "force_n": "Ch 1 Kraft",
        "crosshead_mm": "Ch 1 Weg",
    }
    assert log.time_s[0] == pytest.approx(79.004883)
    assert log.force_n[0] == pytest.approx(-1233.2071)
    assert log.crosshead_mm[0] == pytest.approx(-1.6889933)
    assert log.metadata["date"] == "18.7.2000"


def test_instron8852_units_in_brackets(shared_data):
    log = read_machine_log(
        real(shared_data, "zwick_mts_instron/example2_instron8852_dataLogger.csv")
    )
    assert len(log) == 712
    assert log.columns == {"time_s": "Zeit", "force_n": "Kraft", "crosshead_mm": "Maschine"}
    assert log.units["Kraft"] == "kN" and log.units["MX840A_0_CH 5"] == "°C"
    assert log.force_n[0] == pytest.approx(164.994)
    assert log.time_s[-1] == pytest.approx(146.39)
    assert "Clip-Gauge" in log.channels
    assert log.header["Probe"].startswith("AWA_3_03_Rz")


def test_zwick_txt_layout_with_doubly_encoded_names(shared_data):
    path = real(shared_data, "zwick_txt_layout_random_values/DX56_D_FZ2_WR00_43.TXT")
    # Its values are random: the time runs backwards at the second row, which a log for
    # the sync may not do; read unchecked for the layout alone.
    with pytest.raises(MachineError, match=r"runs backwards at data row 2 \(0.440621 s after"):
        read_machine_log(path)
    log = read_machine_log(path, segment="unchecked")
    assert len(log) > 5000
    assert log.columns == {
        "time_s": "Prüfzeit",
        "force_n": "Standardkraft",
        "crosshead_mm": "Standardweg",
    }
    assert "Traversenweg absolut" in log.channels and "Breitenänderung" in log.channels
    assert log.metadata["width_mm"] == pytest.approx(20.04)
    assert log.metadata["thickness_mm"] == pytest.approx(1.55)
    assert log.metadata["gauge_length_mm"] == pytest.approx(80.0)
    assert log.metadata["clamp_length_mm"] == pytest.approx(120.0)
    assert log.metadata["test_speed_mm_min"] == pytest.approx(6.0)  # 0.1 mm/s
    assert "preload_n" not in log.metadata  # given as "2 MPa": kept in the header only
    assert log.header["Vorkraft"] == "2 MPa"


def test_plain_csv_with_user_named_columns(tmp_path):
    text = "t_ms,F_kN,cross_um,T\n0,0.1,0,20\n500,0.2,250,20\n1000,0.3,500,21\n"
    path = write(tmp_path, text)
    with pytest.raises(MachineError, match=r"no time column .* --log-columns .* time="):
        read_machine_log(path)
    log = read_machine_log(
        path,
        columns={"time": "t_ms", "force": "F_kN", "crosshead": 2},
        units={"time": "ms", "force": "kN", "crosshead": "µm"},
    )
    assert isinstance(log, MachineLog)
    assert np.allclose(log.time_s, [0, 0.5, 1.0])
    assert np.allclose(log.force_n, [100, 200, 300])
    assert np.allclose(log.crosshead_mm, [0, 0.25, 0.5])
    assert log.columns == {"time_s": "t_ms", "force_n": "F_kN", "crosshead_mm": "cross_um"}
    assert np.allclose(log.channels["T"], [20, 20, 21])


def test_units_from_a_unit_row_in_minutes_and_metres(tmp_path):
    text = "Time;Load;Extension\n(min);(kN);(m)\n0,5;1,5;0,001\n1,0;2,5;0,002\n"
    log = read_machine_log(write(tmp_path, text))
    assert np.allclose(log.time_s, [30, 60])
    assert np.allclose(log.force_n, [1500, 2500])
    assert np.allclose(log.crosshead_mm, [1, 2])


@pytest.mark.parametrize("encoding", ["utf-8", "utf-8-sig", "latin-1"])
def test_german_header_in_any_encoding(tmp_path, encoding):
    text = (
        '"Probenbreite"\t15\t"mm"\n"Einspannlänge"\t18\t"cm"\n"Prüfgeschwindigkeit"\t20\t"mm/min"\n'
        '"Prüfzeit"\t"Standardkraft"\t"Standardweg"\n"s"\t"kN"\t"mm"\n'
        "0,0\t0,001\t0,0\n0,5\t0,0125\t0,25\n1,0\t0,025\t0,5\n"
    )
    log = read_machine_log(write(tmp_path, text, encoding))
    assert log.columns["time_s"] == "Prüfzeit"
    assert np.allclose(log.force_n, [1.0, 12.5, 25.0])
    assert log.metadata == {"width_mm": 15.0, "clamp_length_mm": 180.0, "test_speed_mm_min": 20.0}


def test_missing_column_is_a_one_line_error(tmp_path):
    path = write(tmp_path, "Zeit;Kraft\ns;N\n0;1\n1;2\n")
    with pytest.raises(MachineError) as info:
        read_machine_log(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("log.csv: no crosshead column")
    assert "(columns: Zeit, Kraft)" in msg and "crosshead=" in msg
    assert info.value.path == path
    with pytest.raises(MachineError, match=r"no column 'Weg'"):
        read_machine_log(path, crosshead="Weg")


def test_text_in_a_numeric_field_names_line_and_column(tmp_path):
    rows = "\n".join(f"{i}\t{i * 0.5}\t{i * 0.1}" for i in range(20))
    text = "Time\tForce\tPosition\ns\tN\tmm\n" + rows.replace("\t3.5\t", "\tabc\t") + "\n"
    with pytest.raises(MachineError) as info:
        read_machine_log(write(tmp_path, text))
    msg = str(info.value)
    assert "\n" not in msg and "line 10, column 'Force'" in msg and "'abc'" in msg


def test_unknown_unit_and_empty_and_unknown_layout(tmp_path):
    with pytest.raises(MachineError, match=r"force column 'Force' is in 'MPa'"):
        read_machine_log(write(tmp_path, "Time,Force,Position\ns,MPa,mm\n0,1,2\n1,2,3\n"))
    with pytest.raises(MachineError, match=r"empty file"):
        read_machine_log(write(tmp_path, " \r\n\n"))
    with pytest.raises(MachineError, match=r"unknown layout"):
        read_machine_log(write(tmp_path, "just some notes\nabout a test\n"))
    with pytest.raises(MachineError, match=r"cannot read"):
        read_machine_log(tmp_path / "missing.csv")


_PIECES = [b"0", b"1.5", b"-2,5e3", b";", b"\t", b",", b"\n", b"\r\n", b'"', b" ", b"Zeit",
           b"Kraft", b"Weg", b"kN", b"(s)", b"[mm]", b"\xfc", b"\xc3\xbc", b"\xc3", b"nan",
           b"\x00", b"e", b"."]  # fmt: skip


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=600), st.lists(st.sampled_from(_PIECES)).map(b"".join)))
def test_arbitrary_bytes_give_a_log_or_a_machine_error(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.csv"
        path.write_bytes(data)
        read_or_machine_error(path)
