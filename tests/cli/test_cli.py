"""The paperstrain command line: its flags, files and columns are a contract."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from _frames import write_tiffs
from napari_paperstrain.cli import main
from napari_paperstrain.engine import Parameters, analyze, synth


@pytest.fixture(scope="module")
def tiff_sequence(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=8)
    # 16-bit, as a camera would store them; names that sort wrongly as plain text.
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _roi(corners):
    return ",".join(f"{v:.2f}" for v in np.asarray(corners).ravel())


def test_analyze_writes_the_contract_files(tiff_sequence, tmp_path, capsys):
    seq, folder = tiff_sequence
    out = tmp_path / "out"
    # Corners given roughly and in another order.
    corners = seq.corners[[2, 0, 3, 1]] + 1.3
    code = main(["analyze", str(folder), "--roi", _roi(corners), "--out", str(out), "--quiet"])
    assert code == 0
    with open(out / "markers.csv") as f:
        rows = list(csv.DictReader(f))
    for col in ("frame", "grid_row", "grid_col", "y_px", "x_px", "y_mm", "x_mm", "valid"):
        assert col in rows[0]
    n_nodes = seq.spec.n_rows * seq.spec.n_cols
    assert len(rows) == 8 * n_nodes
    assert all(r["valid"] == "1" for r in rows)
    # Natural order: IMG_2 is frame 1, not IMG_10 (there is none) nor IMG_1.
    assert {r["file"] for r in rows if r["frame"] == "1"} == {"IMG_2.tif"}
    with open(out / "strain.csv") as f:
        strain = list(csv.DictReader(f))
    assert [s["frame"] for s in strain] == [str(i) for i in range(8)]
    for col in ("mean_strain_x", "mean_strain_y", "poisson"):
        assert col in strain[0]
    sy = np.array([float(s["mean_strain_y"]) for s in strain])
    np.testing.assert_allclose(sy, seq.true_strain_y, atol=30e-6)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["markers_found"] == n_nodes
    assert summary["res_estimated"] is True
    assert abs(summary["scale_px_per_mm"] - seq.res_px_per_mm) < 0.05
    assert abs(summary["poisson_fit"]["nu0"] - 0.25) < 0.02
    fields = np.load(out / "fields.npz")
    assert fields["eps_y"].shape == (8, seq.spec.n_rows, seq.spec.n_cols)
    assert "results in" in capsys.readouterr().out


def test_a_poisson_fit_on_one_frame_is_a_warning(tiff_sequence, tmp_path, capsys):
    seq, folder = tiff_sequence
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(tmp_path / "o")]
    assert main([*args, "--quiet", "--min-strain-fraction", "0.99"]) == 0
    err = capsys.readouterr().err.splitlines()
    warning = [line for line in err if "Poisson fit" in line]
    assert len(warning) == 1
    assert warning[0].startswith("paperstrain analyze: warning: the Poisson fit rests on 1 frame")
    assert "at frame 7)" in warning[0]


def test_a_frame_without_markers_is_a_warning(tiff_sequence, tmp_path, capsys):
    seq, _ = tiff_sequence
    frames = list(seq.frames)
    rng = np.random.default_rng(4)  # a flash: only the paper's grain is left in frame 3
    frames[3] = 0.8 + rng.normal(0, 0.01, frames[3].shape).astype(frames[3].dtype)
    folder = write_tiffs(frames, tmp_path / "frames")
    args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(tmp_path / "o")]
    assert main([*args, "--quiet"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "no marker" in line]
    assert err == [
        "paperstrain analyze: warning: no marker was tracked in frame 3 of 8: its strains "
        "are empty; check those frames (focus, light, a jump) or the threshold"
    ]
    with open(tmp_path / "o" / "strain.csv") as f:
        row = list(csv.DictReader(f))[3]
    assert row["mean_strain_x"] == row["mean_strain_y"] == row["poisson"] == ""  # not 0


def test_cli_and_engine_agree(tiff_sequence, tmp_path):
    seq, folder = tiff_sequence
    out = tmp_path / "out"
    args = [
        "analyze",
        str(folder),
        "--roi",
        _roi(seq.corners),
        "--res",
        "22",
        "--dot-mm",
        "0.25",
        "--base-m",
        "3",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    from napari_paperstrain.engine.io import open_sequence

    a = analyze(
        open_sequence(folder), seq.corners, Parameters(res_px_per_mm=22, dot_mm=0.25, base_m=3)
    )
    with open(out / "strain.csv") as f:
        sy = np.array([float(r["mean_strain_y"]) for r in csv.DictReader(f)])
    np.testing.assert_array_equal(sy, a.strain.mean_y)
    # Every value of markers.csv, in its column: (row, col) px against the engine's
    # positions and the truth, mm and displacements against the engine's.
    with open(out / "markers.csv") as f:
        rows = list(csv.DictReader(f))
    f, r, c = (np.array([int(x[k]) for x in rows]) for k in ("frame", "grid_row", "grid_col"))
    got = {k: np.array([float(x[k]) for x in rows]) for k in ("y_px", "x_px", "y_mm", "x_mm")}
    got |= {k: np.array([float(x[k]) for x in rows]) for k in ("dy_mm", "dx_mm")}
    for k, want in [
        ("y_px", a.positions[..., 0]),
        ("x_px", a.positions[..., 1]),
        ("y_mm", a.strain.positions_mm[..., 0]),
        ("x_mm", a.strain.positions_mm[..., 1]),
        ("dy_mm", a.strain.displacement_mm[..., 0]),
        ("dx_mm", a.strain.displacement_mm[..., 1]),
    ]:
        np.testing.assert_allclose(got[k], want[f, r, c], rtol=1e-9, atol=1e-9, err_msg=k)
    truth = seq.true_positions[f, r, c]
    # Where: median 0.071 px off, the paper's texture biasing each dot the same way in
    # every frame (docs/method.md: where a hundredth of a pixel holds); x and y swapped, or a
    # half-pixel shift, would be 0.5 px and more.
    assert np.median(np.hypot(got["y_px"] - truth[:, 0], got["x_px"] - truth[:, 1])) < 0.15
    # How far they moved: median 0.009 px from the truth (the demo's noise is 0.01).
    start = {k: got[k][f == 0][r * a.grid_shape[1] + c] for k in ("y_px", "x_px")}
    t0 = seq.true_positions[0, r, c]
    moved = np.hypot(got["y_px"] - start["y_px"] - (truth[:, 0] - t0[:, 0]),
                     got["x_px"] - start["x_px"] - (truth[:, 1] - t0[:, 1]))  # fmt: skip
    assert np.median(moved) < 0.02


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["analyze", "/nonexistent/frames", "--roi", "1,2,3,4,5,6,7,8"], "nonexistent"),
        (["analyze", "{folder}", "--roi", "1,2,3"], "--roi needs 8 values"),
        (["analyze", "{folder}", "--roi", "a,b,c,d,e,f,g,h"], "not numbers"),
        (["analyze", "{folder}", "--roi=-50,0,-50,100,100,100,100,0"], "outside"),
        (["analyze", "{folder}", "--roi", "{roi}", "--base-m", "0"], "base m"),
        (["analyze", "{folder}", "--roi", "{shifted}"], "not on a dot"),
    ],
)
def test_bad_input_gives_one_line_and_nonzero_exit(tiff_sequence, tmp_path, capsys, args, message):
    seq, folder = tiff_sequence
    shifted = seq.corners + np.array([0.5, 0.5]) * seq.res_px_per_mm
    fill = {"folder": str(folder), "roi": _roi(seq.corners), "shifted": _roi(shifted)}
    args = [a.format(**fill) for a in args] + ["--out", str(tmp_path / "o"), "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_demo_prints_results_beside_the_truth(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert "truth 0.2500" in out and "microstrain" in out
    assert (tmp_path / "strain.csv").is_file()
    # The demo paper has fibres across some dots: named on stderr and in summary.json.
    suspect = json.loads((tmp_path / "summary.json").read_text())["suspect_dots"]
    assert len(suspect) >= 4 and all(len(rc) == 2 for rc in suspect)
    (line,) = [x for x in err.splitlines() if "crossed by a fibre" in x]
    assert line.startswith("paperstrain demo: warning: ") and f"({suspect[0][0]}, " in line


def test_demo_refuses_a_folder_of_the_users_before_any_work(tmp_path, capsys, monkeypatch):
    # Its default, ./paperstrain-demo, can be anything in the folder the user is in.
    mine = tmp_path / "paperstrain-demo"
    mine.mkdir()
    (mine / "thesis.tex").write_text("chapter 3")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(synth, "demo_sequence", lambda: pytest.fail("generated the demo"))
    assert main(["demo", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"paperstrain demo: error: --out: results folder {mine} holds other")
    assert "thesis.tex" in err and len(err.splitlines()) == 1
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "napari_paperstrain.cli", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "analyze" in out.stdout and "verify" in out.stdout and "demo" in out.stdout


def test_raw_routes_give_the_linear_routes_strains(tmp_path):
    """``--raw-route mosaic`` and ``balanced`` (the default, auto) read DNGs without
    LibRaw's RGB output: the same analysis as the linear route, to the truth's 30e-6."""
    from napari_paperstrain.engine.synth import write_dng

    seq = synth.demo_sequence(n_frames=4)
    folder = tmp_path / "dng"
    folder.mkdir()
    for i, frame in enumerate(seq.frames):
        write_dng(folder / f"IMG_{i + 1}.DNG", frame)
    strains = {}
    for route in ("linear", "mosaic", "balanced", "auto"):
        out = tmp_path / route
        args = ["analyze", str(folder), "--roi", _roi(seq.corners), "--out", str(out)]
        flags = [] if route == "auto" else ["--raw-route", route]  # auto: the default
        assert main([*args, *flags, "--quiet"]) == 0
        taken = json.loads((out / "summary.json").read_text())["raw_route"]
        assert taken == ("balanced" if route == "auto" else route)
        with open(out / "strain.csv") as f:
            rows = list(csv.DictReader(f))
        strains[route] = np.array(
            [[float(r["mean_strain_x"]), float(r["mean_strain_y"])] for r in rows]
        )
    assert (tmp_path / "auto" / "strain.csv").read_bytes() == (
        tmp_path / "balanced" / "strain.csv"
    ).read_bytes()
    # The grey frames differ by LibRaw's 16-bit rounding (2.5e-5): well under a microstrain.
    np.testing.assert_allclose(strains["mosaic"], strains["linear"], rtol=0, atol=1e-6)
    for route in ("mosaic", "balanced"):
        np.testing.assert_allclose(strains[route][:, 1], seq.true_strain_y, atol=30e-6)
