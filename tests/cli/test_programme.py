"""``paperstrain programme``: specimen sets per direction, their statistics and reports.

Six generated specimens (three MD, three CD) between two plates, each with its own Poisson's
ratio, a machine log of a known linear force law (its own stiffness) and its own grammage,
plus one CD specimen without a machine log; run on a local dask cluster of two workers.
The truth of each property is computed here from the generated strain and force law alone.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import napari_paperstrain.engine.synth._plates as sp
from _frames import write_tiffs
from napari_paperstrain.cli import build_parser, main, rig_options
from napari_paperstrain.engine import Parameters
from napari_paperstrain.project import new_project, results_dir, rig_record, save_project
from napari_paperstrain.workflow import (
    PROGRAMME_COLUMNS,
    SPECIMEN_COLUMNS,
    SUMMARY_COLUMNS,
    ProgrammeError,
    Specimen,
    heterogeneity,
    read_programme,
    specimen_properties,
    statistics,
)

DT, INTERVAL, START, SPEED = 1.37, 1.0, 3.0, 0.03  # s, s, s, mm/s: 2.3 % at the last frame
CLAMP, WIDTH, THICKNESS = 7.0, 15.0, 0.1  # mm: rig_sequence's clamps are 7 pitches apart
N_FRAMES = 8
G_N = 9.80665
# specimen: direction, Poisson's ratio, force law (N per mm of crosshead), grammage (g/m^2),
# width in the programme (None: the project's 15 mm)
SPECIMENS = {
    "M1": ("MD", 0.40, 1200.0, 80.0, None),
    "M2": ("MD", 0.42, 1150.0, 81.5, 14.8),
    "M3": ("MD", 0.38, 1260.0, 79.0, None),
    "C1": ("CD", 0.20, 600.0, 80.5, None),
    "C2": ("CD", 0.18, 650.0, 78.5, None),
    "C3": ("CD", 0.22, 620.0, 82.0, 15.2),
}
# |measured / true - 1| over the six specimens, measured 2026-12: strength and its index
# 1.0e-5, stretch 2.3e-4, TEA 2.2e-4, stiffness 2.5e-4 (the optical strain), nu0 3.6e-4,
# nu_fit 3.3e-4. The tolerance is the lab's 1 %, 28x the worst.
REL_TOL = 0.01


def _strains() -> np.ndarray:
    t = np.arange(N_FRAMES) * INTERVAL
    return SPEED * np.maximum(t + DT - START, 0.0) / CLAMP


def _rig_flags(seq, folder: Path, log: bool) -> list[str]:
    flags = [
        "--fixed-plate",
        ",".join(f"{v:.1f}" for v in seq.fixed_region),
        "--moving-plate",
        ",".join(f"{v:.1f}" for v in seq.moving_region),
        "--plate-pattern",
        "3,7",
    ]
    if log:
        flags += [
            "--machine-log",
            str(folder / "machine.csv"),
            "--frame-interval",
            str(INTERVAL),
            "--width-mm",
            str(WIDTH),
            "--thickness-mm",
            str(THICKNESS),
            "--clamp-length-mm",
            str(CLAMP),
        ]
    return flags


def _project(seq, folder: Path, flags: list[str]) -> Path:
    args = build_parser().parse_args(["analyze", "x", "--out", "x", *flags])
    record = rig_record(rig_options(args), folder)
    params = Parameters(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    project = new_project(
        folder / "frames", seq.corners, params, None, folder / "p.json", rig=record
    )
    return save_project(project).path


def _specimen(folder: Path, poisson: float, stiffness: float | None, seed: int) -> Path:
    """A specimen's frames, machine log (a force ``stiffness`` times the crosshead) and project."""
    seq = sp.rig_sequence(_strains(), poisson=poisson, seed=seed)
    write_tiffs(seq.frames, folder / "frames", "IMG_{:03d}.tif")
    if stiffness is not None:
        mt = np.arange(0.0, 12.0, 0.02)
        cross = SPEED * np.maximum(mt - START, 0.0)
        rows = [f"{a:.2f},{stiffness * c:.5f},{c:.6f}" for a, c in zip(mt, cross, strict=True)]
        (folder / "machine.csv").write_text(
            "Time [s],Force [N],Crosshead [mm]\n" + "\n".join(rows)
        )
    return _project(seq, folder, _rig_flags(seq, folder, stiffness is not None))


def _truth(stiffness: float, grammage: float, width: float, poisson: float) -> dict:
    """ISO 1924-2's properties of the generated test, from its strain and force law alone."""
    eps = _strains()
    force = stiffness * CLAMP * eps  # the crosshead is the clamps' travel: strain * clamp
    strength = force.max() / width
    tea = 1000.0 * float(np.sum((force[1:] + force[:-1]) * np.diff(eps)) / 2) / width
    s_b = stiffness * CLAMP / width
    return {
        "tensile_strength_kn_m": strength,
        "tensile_index_nm_g": 1000 * strength / grammage,
        "stretch_at_break_pct": 100 * eps[-1],
        "tea_j_m2": tea,
        "tea_index_j_g": tea / grammage,
        "tensile_stiffness_kn_m": s_b,
        "tensile_stiffness_index_knm_g": s_b / grammage,
        "breaking_length_km": 1000 * strength / grammage / G_N,
        "modulus_mpa": s_b / THICKNESS,
        "nu0": poisson,
        "nu_fit": poisson,
    }


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """The six specimens and a seventh (CD, no machine log) in ``lab/``, and the programme."""
    root = tmp_path_factory.mktemp("programme")
    lines = [",".join(PROGRAMME_COLUMNS)]
    for i, (name, (direction, nu, k, g, b)) in enumerate(SPECIMENS.items()):
        _specimen(root / name, nu, k, seed=10 + i)
        width = "" if b is None else str(b)
        lines.append(f"{name}/p.json,{name},{direction},{g},{width},{THICKNESS},23 C 50 % RH,")
    _specimen(root / "C4", 0.21, None, seed=20)
    lines.append('C4/p.json,C4,cd,80.0,,,23 C 50 % RH,"no log, camera only"')
    path = root / "programme.csv"
    path.write_text("\n".join(lines) + "\n")
    return root, path


def _read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(text: str) -> float:
    return float(text) if text else math.nan


# Seven generated tests rendered and analysed, three reports drawn: 2 min at load 8 on two
# cores (other jobs), the rendering a third of it.
@pytest.mark.slow
def test_programme_gives_each_property_and_the_statistics_per_direction(lab, capsys):
    root, path = lab
    out = root / "out"
    code = main(["programme", str(path), "--out", str(out), "--workers", "2", "--quiet"])
    captured = capsys.readouterr()
    printed = captured.out.splitlines()
    assert code == 0, printed
    assert printed[-1].startswith("7 of 7 specimens done, 0 failed (")
    assert captured.err.splitlines() == [
        "paperstrain programme: warning: 3 MD specimens; ISO 1924-2 asks for at least 10 per "
        "direction",
        "paperstrain programme: warning: 4 CD specimens; ISO 1924-2 asks for at least 10 per "
        "direction",
    ]
    m2 = next(line for line in printed if line.startswith("M2  MD  ok  nu_MD-CD at zero strain "))
    assert float(m2.split()[7].rstrip(",")) == pytest.approx(0.42, rel=REL_TOL)
    assert any(
        line.startswith("C4  CD  ok  nu_CD-MD") and "no machine log" in line for line in printed
    )
    rows = {r["specimen"]: r for r in _read(out / "programme_specimens.csv")}
    with open(out / "programme_specimens.csv") as f:
        assert tuple(f.readline().strip().split(",")) == SPECIMEN_COLUMNS
    truths = {}
    for name, (direction, nu, k, g, b) in SPECIMENS.items():
        r = rows[name]
        assert (r["direction"], r["status"], r["force_note"]) == (direction, "ok", "")
        assert r["poisson_name"] == ("nu_MD-CD" if direction == "MD" else "nu_CD-MD")
        truths[name] = _truth(k, g, b or WIDTH, nu)
        for key, true in truths[name].items():
            assert float(r[key]) == pytest.approx(true, rel=REL_TOL), (name, key)
    # No log: the Poisson's ratios, and every force-derived property empty with the reason.
    c4 = rows["C4"]
    assert (
        c4["status"] == "ok" and c4["direction"] == "CD" and c4["notes"] == "no log, camera only"
    )
    assert float(c4["nu0"]) == pytest.approx(0.21, rel=REL_TOL)
    assert c4["tensile_strength_kn_m"] == c4["tea_j_m2"] == c4["breaking_length_km"] == ""
    assert "no machine log" in c4["force_note"]

    summary = _read(out / "programme_summary.csv")
    with open(out / "programme_summary.csv") as f:
        assert tuple(f.readline().strip().split(",")) == SUMMARY_COLUMNS
    by = {(s["direction"], s["property"]): s for s in summary}
    assert ("MD", "nu0_MD-CD") in by and ("CD", "nu_fit_CD-MD") in by
    for direction in ("MD", "CD"):
        names = [n for n, v in SPECIMENS.items() if v[0] == direction]
        for key in truths["M1"]:
            prop = f"{key}_{'MD-CD' if direction == 'MD' else 'CD-MD'}" if key[:2] == "nu" else key
            s = by[(direction, prop)]
            with_c4 = direction == "CD" and key[:2] == "nu"
            measured = [float(rows[n][key]) for n in names + (["C4"] if with_c4 else [])]
            n = len(measured)
            assert int(s["n"]) == n
            # Against the specimens' own values, computed here: mean, SD (n - 1), t interval.
            mean, sd = np.mean(measured), np.std(measured, ddof=1)
            half = stats.t.ppf(0.975, n - 1) * sd / np.sqrt(n)
            assert float(s["mean"]) == pytest.approx(mean, rel=1e-12)
            assert float(s["sd"]) == pytest.approx(sd, rel=1e-9)
            assert float(s["cov_pct"]) == pytest.approx(100 * sd / abs(mean), rel=1e-9)
            assert float(s["ci95_low"]) == pytest.approx(mean - half, rel=1e-9)
            assert float(s["ci95_high"]) == pytest.approx(mean + half, rel=1e-9)
            # And against the truth: each value within 1 %, so the mean within 1 % and the
            # SD within 1 % of the mean (the SD of the errors).
            true = [truths[n_][key] for n_ in names] + ([0.21] if with_c4 else [])
            assert float(s["mean"]) == pytest.approx(np.mean(true), rel=REL_TOL)
            assert abs(float(s["sd"]) - np.std(true, ddof=1)) < 2 * REL_TOL * np.mean(true)
    _check_programme_report(out / "programme_report.html")

    # Again: every result is current, nothing is rerun, the same tables come out.
    before = (out / "programme_summary.csv").read_bytes()
    assert main(["programme", str(path), "--out", str(out), "--quiet", "--no-report"]) == 0
    assert (out / "programme_summary.csv").read_bytes() == before

    # The analysis report of one specimen, from its results folder alone.
    assert main(["report", str(results_dir(root / "M1" / "p.json"))]) == 0
    assert capsys.readouterr().out.strip().endswith("report.html")
    page = (results_dir(root / "M1" / "p.json") / "report.html").read_text()
    assert _images(page) == [
        "force-strain",
        "poisson",
        "profiles",
        "maps",
        "sync",
        "heterogeneity",
    ]
    c4_results = results_dir(root / "C4" / "p.json")
    assert (
        main(["report", str(c4_results), "--out", str(root / "c4.html"), "--levels", "0.5,1"]) == 0
    )
    text = (root / "c4.html").read_text()
    assert _images(text) == ["poisson", "profiles", "maps", "heterogeneity"]
    assert "No force-strain plot: no machine log" in text


def _images(page: str) -> list[str]:
    """The alt texts of the page's images, each checked to be a decodable PNG."""
    import base64

    found = re.findall(r'<img alt="([^"]*)" src="data:image/png;base64,([^"]+)">', page)
    for _, data in found:
        assert base64.b64decode(data, validate=True)[:8] == b"\x89PNG\r\n\x1a\n"
    assert page.count("<img") == len(found)
    assert "http://" not in page and "https://" not in page  # self-contained
    return [alt for alt, _ in found]


def _check_programme_report(path: Path) -> None:
    page = path.read_text()
    assert _images(page) == ["force-strain MD CD", "poisson MD CD", "properties"]
    assert "C4: no machine log in the project" in page
    assert "nu_CD-MD, nu_MD-CD" in page


def test_heterogeneity_per_frame_against_numpy():
    rng = np.random.default_rng(7)
    eps = rng.normal(0.01, 0.002, (3, 4, 5))
    valid = rng.random((3, 4, 5)) > 0.2
    eps[~valid] = np.nan
    h = heterogeneity(eps, valid)
    for f in range(3):
        x = eps[f][valid[f]]
        assert h["n"][f] == len(x)
        assert h["sd"][f] == pytest.approx(np.std(x, ddof=1), rel=1e-12)
        assert h["cov_pct"][f] == pytest.approx(100 * np.std(x, ddof=1) / np.mean(x), rel=1e-12)
        assert h["p95"][f] == pytest.approx(np.percentile(x, 95), rel=1e-12)


def test_statistics_of_known_values():
    # Three values 1, 2, 3: mean 2, SD 1; t(0.975, 2) = 4.30265 (printed tables).
    s = statistics([1.0, None, 2.0, 3.0])
    assert (s["n"], s["mean"], s["sd"]) == (3, 2.0, 1.0)
    assert s["cov_pct"] == 50.0
    assert s["ci95_high"] - 2.0 == pytest.approx(4.30265 / math.sqrt(3), rel=1e-6)
    assert statistics([5.0])["sd"] is None and statistics([])["mean"] is None


def _programme(tmp_path: Path, *rows: str, header: str | None = None) -> Path:
    (tmp_path / "a").mkdir(exist_ok=True)
    for name in ("p.json", "q.json"):
        (tmp_path / "a" / name).write_text("{}")
    path = tmp_path / "programme.csv"
    path.write_text("\n".join([header or ",".join(PROGRAMME_COLUMNS), *rows]) + "\n")
    return path


@pytest.mark.parametrize(
    ("rows", "header", "message"),
    [
        (["a/p.json,S1,XD,80,,,,"], None, "row 2, direction: 'XD' is neither MD nor CD"),
        (["a/p.json,S1,MD,,,,,"], None, "row 2, grammage_g_m2: empty; give the grammage"),
        (["a/p.json,S1,MD,-3,,,,"], None, "row 2, grammage_g_m2: '-3' is not a positive"),
        (["a/p.json,S1,MD,80,abc,,,"], None, "row 2, width_mm: 'abc' is not a positive number"),
        (["a/x.json,S1,MD,80,,,,"], None, "row 2, project: "),
        ([",S1,MD,80,,,,"], None, "row 2, project: empty; give the saved project's path"),
        (
            ["a/p.json,S1,MD,80,,,,", "a/q.json,S1,CD,80,,,,"],
            None,
            "row 3, specimen: 'S1' is also on row 2",
        ),
        (["a/p.json,S1,MD,80,,,,", "a/./p.json,S2,CD,80,,,,"], None, "row 3, project: "),
        (["a/p.json,S1,MD,80,,,,,x"], None, "row 2: 9 cells for 8 columns"),
        ([], None, "no specimen rows"),
        (["a/p.json,S1,80"], "project,specimen,grammage_g_m2", "row 1: no column direction"),
        (
            ["a/p.json,S1,MD,80,1"],
            "project,specimen,direction,grammage_g_m2,wdth",
            "unknown column 'wdth'",
        ),
    ],
)
def test_a_bad_programme_file_is_one_line_naming_row_and_field(tmp_path, rows, header, message):
    path = _programme(tmp_path, *rows, header=header)
    with pytest.raises(ProgrammeError, match=re.escape(message)) as info:
        read_programme(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_programme_reads_relative_projects_and_blank_lines(tmp_path):
    path = _programme(tmp_path, "a/p.json,S1,md,80,15,0.1,23 C,", "", "a/q.json,S2,CD,81,,,,")
    p = read_programme(path)
    assert [(s.specimen, s.direction, s.row) for s in p.specimens] == [
        ("S1", "MD", 2),
        ("S2", "CD", 4),
    ]
    assert p.specimens[0].project == tmp_path / "a" / "p.json"
    assert (p.specimens[0].width_mm, p.specimens[1].width_mm) == (15.0, None)


def test_the_command_reports_a_bad_programme_in_one_line(tmp_path, capsys):
    path = _programme(tmp_path, "a/p.json,S1,XD,80,,,,")
    assert main(["programme", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("paperstrain programme: error: ") and "direction" in err
    assert len(err.splitlines()) == 1


def test_report_of_a_folder_without_results_is_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no strain.csv and summary.json" in err[0]


def test_results_folder_with_a_report_can_be_replaced(tmp_path):
    from napari_paperstrain.workflow import MARKER_FILE, check_replaceable

    # A results folder this program wrote (its marker file) with a report beside them.
    for name in ("strain.csv", "summary.json", "report.html", MARKER_FILE):
        (tmp_path / name).write_text("x")
    check_replaceable(tmp_path)  # no error: the report is drawn from the results alone
    (tmp_path / "mine.txt").write_text("x")
    with pytest.raises(ValueError, match="holds other files"):
        check_replaceable(tmp_path)


ZWICK = "testing_machine/zwick_mts_instron/example_zwick_testxpert_film.csv"


def _zwick_table(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Time (s) and force (N) of the testXpert export, parsed here on their own: 16 header
    lines, a name row and a unit row, then tab-separated numbers."""
    lines = path.read_text(encoding="latin-1").splitlines()
    names = [n.strip('"') for n in lines[16].split("\t")]
    assert names[:3] == ["Prüfzeit", "Standardweg", "Standardkraft"]
    table = np.array([[float(v) for v in line.split("\t")] for line in lines[18:] if line])
    return table[:, 0], table[:, 2]


@pytest.mark.slow  # one generated test rendered and analysed, a 18,876-row log read: 8-27 s
def test_a_specimen_with_a_real_testxpert_log(shared_data, tmp_path, capsys):
    """The generated frames of a specimen with the real Zwick film export as its machine log:
    the frames taken every 2 s from 2 s of machine time (the shift given), the width from the
    export's header (11.4 mm), the force from the export's own samples."""
    log = shared_data / ZWICK
    interval, shift, n = 2.0, 2.0, 8
    eps = 0.003 * np.arange(n)
    seq = sp.rig_sequence(eps, camera_shift_px=(0.0, 0.0), camera_rotation_deg=0.0, poisson=0.3)
    folder = tmp_path / "Z1"
    write_tiffs(seq.frames, folder / "frames", "IMG_{:03d}.tif")
    flags = [
        "--machine-log",
        str(log),
        "--frame-interval",
        str(interval),
        "--time-shift",
        str(shift),
    ]
    _project(seq, folder, flags)
    path = tmp_path / "programme.csv"
    path.write_text(",".join(PROGRAMME_COLUMNS) + "\nZ1/p.json,Z1,MD,70,,0.2,,film\n")
    assert main(["programme", str(path), "--workers", "1", "--quiet", "--no-report"]) == 0
    capsys.readouterr()
    row = _read(tmp_path / "programme.results" / "programme_specimens.csv")[0]
    t, f = _zwick_table(log)
    # The force comes from the log's own samples within the frames' span (so the
    # properties do not depend on the frame rate): F_max is read off the file here.
    span = (t >= shift) & (t <= shift + interval * (n - 1))
    fmax = float(f[span].max())
    width = 11.4
    # The strain-dependent properties interpolate the frames' strain onto the log's
    # samples (engine.rig, tested in tests/engine/rig/test_tensile_rate.py): the
    # programme must report the specimen's tensile.json as it is.
    own = json.loads((folder / "p.results" / "tensile.json").read_text())
    truth = {
        "tensile_strength_kn_m": fmax / width,
        "tensile_index_nm_g": 1000 * fmax / width / 70,
        "stretch_at_break_pct": own["stretch_at_break_pct"],
        "tea_j_m2": own["tea_j_m2"],
        "tensile_stiffness_kn_m": own["tensile_stiffness_kn_m"],
        "breaking_length_km": 1000 * fmax / width / 70 / G_N,
        "modulus_mpa": own["tensile_stiffness_kn_m"] / 0.2,
        "nu0": 0.3,
    }
    assert row["status"] == "ok" and float(row["width_mm"]) == width
    for key, true in truth.items():
        assert float(row[key]) == pytest.approx(true, rel=REL_TOL), key


@pytest.mark.slow  # two reports drawn: 5-11 s
def test_run_and_batch_write_the_report_when_asked(tmp_path, capsys):
    from napari_paperstrain.engine import synth

    seq = synth.demo_sequence(n_frames=4)
    folder = tmp_path / "t1"
    write_tiffs(seq.frames, folder / "frames")
    project = new_project(
        folder / "frames", seq.corners, Parameters(dot_mm=0.25), None, folder / "p.json"
    )
    path = save_project(project).path
    assert main(["run", str(path), "--quiet", "--report"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == f"report in {results_dir(path) / 'report.html'}"
    page = (results_dir(path) / "report.html").read_text()
    assert _images(page) == ["poisson", "profiles", "maps", "heterogeneity"]
    (results_dir(path) / "report.html").unlink()
    # Current results are not rerun, and the report is written all the same.
    assert main(["batch", str(path), "--quiet", "--report"]) == 0
    assert "results up to date" in capsys.readouterr().out
    assert _images((results_dir(path) / "report.html").read_text())[0] == "poisson"


@pytest.mark.slow  # a report drawn, then Chromium started three times: 15-30 s
def test_the_report_in_a_headless_browser(tmp_path):
    """Every figure of a report present and decoded by a real browser (Chromium, headless)."""
    if shutil.which("chromium") is None:
        pytest.skip("chromium not installed (apt-get install -y chromium)")
    from napari_paperstrain.engine import synth

    seq = synth.demo_sequence(n_frames=4)
    write_tiffs(seq.frames, tmp_path / "frames")
    out = tmp_path / "out"
    roi = ",".join(repr(float(v)) for v in seq.corners.ravel())
    assert main(["analyze", str(tmp_path / "frames"), "--roi", roi, "--dot-mm", "0.25",
                 "--out", str(out), "--quiet"]) == 0  # fmt: skip
    assert main(["report", str(out)]) == 0
    script = Path(__file__).resolve().parents[2] / "scripts" / "report_screenshot.py"
    shot = tmp_path / "shot.png"
    done = subprocess.run(
        [sys.executable, str(script), str(out / "report.html"), "--png", str(shot), "--expect",
         "4"], capture_output=True, text=True, timeout=300, check=False
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "images 4, with base64 PNG data 4, decoded by the browser 4" in done.stdout
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # A page whose image is broken is caught: the browser decodes none of it.
    page = (out / "report.html").read_text()
    bad = re.sub(r"base64,[^\"]{40}", "base64,AAAA", page, count=1)
    (tmp_path / "bad.html").write_text(bad)
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "bad.html")],
                          capture_output=True, text=True, timeout=300, check=False)  # fmt: skip
    assert done.returncode == 1 and "the browser decoded 3 of 4 images" in done.stdout


def _results(folder: Path, eps: np.ndarray, force: np.ndarray, tensile: dict) -> Path:
    """A results folder written by hand: summary.json, strain.csv and tensile.json."""
    folder.mkdir()
    fit = {"nu0": 0.3, "slope": 0.0, "frames": [2, 3, 4]}
    (folder / "summary.json").write_text(json.dumps({"poisson_fit": fit}))
    lines = ["frame,file,mean_strain_y,poisson,used_in_fit,force_n,crosshead_mm"]
    pairs = zip(eps.tolist(), force.tolist(), strict=True)
    lines += [f"{i},,{e},0.3,{int(i >= 2)},{f},{7 * e}" for i, (e, f) in enumerate(pairs)]
    (folder / "strain.csv").write_text("\n".join(lines) + "\n")
    (folder / "tensile.json").write_text(json.dumps(tensile))
    return folder


def test_a_specimen_analysed_without_a_width_takes_the_programmes(tmp_path):
    eps = np.array([0.0, 0.002, 0.004, 0.006, 0.008, 0.010])
    force = np.array([0.0, 10.0, 20.0, 30.0, 35.0, 33.0])  # the peak at 0.8 %
    why = "no specimen width (give --width-mm, or a log whose header has it)"
    none = {"width_mm": None, "thickness_mm": None, "clamp_length_mm": 7.0, "error": why,
            "tensile_strength_kn_m": None}  # fmt: skip
    folder = _results(tmp_path / "r", eps, force, none)
    s = Specimen(tmp_path / "p.json", "S1", "MD", 80.0, width_mm=15.0, thickness_mm=0.1)
    p = specimen_properties(s, folder)
    assert p["force_note"] == "" and p["width_mm"] == 15.0
    assert p["tensile_strength_kn_m"] == pytest.approx(35.0 / 15.0, rel=1e-12)
    assert p["tensile_index_nm_g"] == pytest.approx(1000 * 35.0 / 15.0 / 80.0, rel=1e-12)
    assert p["stretch_at_break_pct"] == pytest.approx(0.8, rel=1e-12)
    tea = 1000 * (0.002 * (5 + 15 + 25) + 0.002 * 32.5) / 15.0  # trapezoids up to the peak
    assert p["tea_j_m2"] == pytest.approx(tea, rel=1e-12)
    # The steepest line over 5 samples (the engine's window for so few): the first five.
    slope = np.polyfit(eps[:5], force[:5] / 15.0, 1)[0]
    assert p["tensile_stiffness_kn_m"] == pytest.approx(slope, rel=1e-9)
    assert p["modulus_mpa"] == pytest.approx(p["tensile_stiffness_kn_m"] / 0.1, rel=1e-12)
    assert (p["nu0"], p["nu_fit"]) == (0.3, pytest.approx(0.3))
    # Without a width in the programme either, the analysis's reason is the note.
    p = specimen_properties(Specimen(tmp_path / "p.json", "S1", "MD", 80.0), folder)
    assert (
        p["tensile_strength_kn_m"] is None and p["force_note"] == f"no tensile properties: {why}"
    )


@pytest.mark.slow  # a local cluster started: 5-9 s
def test_a_specimen_whose_project_fails_is_reported_and_left_out(tmp_path, capsys):
    path = _programme(tmp_path, "a/p.json,S1,MD,80,,,,", "a/q.json,S2,MD,80,,,,")
    (tmp_path / "a" / "q.json").write_text("not json")
    assert main(["programme", str(path), "--workers", "1", "--quiet"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("S1  MD  FAILED: ") and out[1].startswith("S2  MD  FAILED: ")
    assert out[-1].startswith("0 of 2 specimens done, 2 failed (")
    rows = _read(tmp_path / "programme.results" / "programme_specimens.csv")
    assert [r["status"][:7] for r in rows] == ["FAILED:", "FAILED:"]
    summary = _read(tmp_path / "programme.results" / "programme_summary.csv")
    assert {s["n"] for s in summary} == {"0"} and {s["mean"] for s in summary} == {""}
    page = (tmp_path / "programme.results" / "programme_report.html").read_text()
    assert "S2: FAILED: " in page and _images(page) == []
