"""``paperstrain verify``: Table 1 of the paper, on generated paper or on a photograph."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._verify as verify
from napari_paperstrain.cli import main
from napari_paperstrain.engine import REFINES, synth


def _rows(text: str) -> dict[str, list[float]]:
    """The printed table's numbers by sequence label (after the two header lines)."""
    rows = {}
    for line in text.splitlines():
        label, numbers = line[:34].strip(), line[34:].split()
        if label and numbers and numbers[0].replace(".", "", 1).isdigit():
            rows[label] = [float(v) for v in numbers if "/" not in v]
    return rows


def test_verify_prints_and_writes_table1_below_the_papers_errors(tmp_path, capsys):
    argv = ["verify", "--frames", "3", "--refine", "correlation", "--out", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    table = (tmp_path / "table1.txt").read_text()
    assert table.strip() in out
    assert not (tmp_path / "table1_estimators.txt").exists()  # one estimator: no side by side
    rows = _rows(table)
    assert len(rows) == len(verify.CASES) + 2  # the five motions, then two noise levels
    for label, kind, _ in verify.CASES:
        mean_x, mean_y, max_x, max_y, lost = rows[label]
        paper_x, paper_y = verify.PAPER_TABLE1[kind][:2]
        # Below half the paper's errors on every motion (3 times on rotation, the closest),
        # and within the engine tests' bounds (tests/engine/test_accuracy.py).
        assert mean_x < paper_x / 2 and mean_y < paper_y / 2, (label, rows[label])
        assert max(mean_x, mean_y) <= 0.002 and max(max_x, max_y) <= 0.004
        assert lost == 0
    for sigma in (0.01, 0.03):
        *_, crb, lost = rows[f"Translation 2 px, noise {sigma:g}"]
        assert 1.0 <= crb < 1.5 and lost == 0  # within 50 % of the Cramer-Rao bound


def _estimator_rows(text: str) -> dict[str, list[float]]:
    """The side-by-side table's numbers by label: (mean x, mean y, max x, max y, lost) of
    each estimator in turn, then the paper's four."""
    rows = {}
    for line in text.splitlines()[3:]:
        label, fields = line[:26].strip(), line[26:].split()
        rows[label] = [float(v) for f in fields for v in f.split("/")]
    return rows


def test_three_estimators_side_by_side_show_the_paraboloids_pixel_locking():
    """On the noise-free 2 px translation the dot template and the correlation find the
    motion; the paper's paraboloid on the filter's maximum locks towards whole pixels."""
    label, kind, amount = verify.CASES[0]
    by_refine = {r: [verify.run_case(label, kind, amount, n_frames=2, refine=r)] for r in REFINES}
    text = verify.format_estimators(by_refine)
    top, head = text.splitlines()[:2]
    assert top.split() == ["correlation", "dots", "paraboloid", "paper", "(Table", "1)"]
    assert head.split().count("mean") == 4 and head.split().count("x/y") == 8
    values = _estimator_rows(text)[label]
    assert len(values) == 3 * 5 + 4
    corr, dots, para, paper = values[0:5], values[5:10], values[10:15], values[15:]
    assert paper == list(verify.PAPER_TABLE1[kind])
    # Measured (2 frames): correlation 0.0000 / 0.0000, dots 0.0000 / 0.0000 (~3e-5 px),
    # paraboloid 0.0198 / 0.0231 px mean x / y, ten times the paper's own 0.0019 / 0.0021.
    assert max(corr[:4]) < 0.001 and max(dots[:4]) < 0.001
    assert min(para[:4]) > 0.01 and min(para[:2]) > max(paper[:2])
    assert corr[4] == dots[4] == para[4] == 0  # nothing lost


@pytest.mark.slow
def test_verify_refine_all_writes_the_estimators_beside_table1(tmp_path, capsys):
    # The default --refine all: Table 1 with correlation, as --refine correlation writes
    # it, and the five motions with each estimator beside the paper's (about 9 s).
    assert main(["verify", "--frames", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    table = (tmp_path / "table1.txt").read_text()
    side = (tmp_path / "table1_estimators.txt").read_text()
    assert table.strip() in out and side.strip() in out
    assert len(_rows(table)) == len(verify.CASES) + 2
    rows = _estimator_rows(side)
    assert list(rows) == [label for label, _, _ in verify.CASES]
    for label, _, _ in verify.CASES:
        corr, dots, para = rows[label][0:5], rows[label][5:10], rows[label][10:15]
        assert corr[:4] == _rows(table)[label][:4]  # the same run as table1.txt's
        # Measured (3 frames): correlation and dots <= 0.0022 px, paraboloid 0.019-0.024.
        assert max(corr[:4]) < 0.004 and max(dots[:4]) < 0.004, (label, rows[label])
        assert min(para[:2]) > max(corr[:2]) and min(para[:2]) > max(dots[:2])


def test_verify_moves_a_given_photograph(tmp_path, capsys):
    seq = synth.demo_sequence(n_frames=1)
    image = tmp_path / "paper.tif"
    tifffile.imwrite(image, np.round(seq.frames[0] * 65535).astype(np.uint16))
    roi = ",".join(f"{v:.2f}" for v in np.asarray(seq.corners).ravel())
    argv = ["verify", "--image", str(image), "--roi", roi, "--frames", "3"]
    assert main([*argv, "--refine", "correlation"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert set(rows) == {label for label, _, _ in verify.CASES}
    for label, kind, _ in verify.CASES:
        # A real paper's texture and fibres: still better than the paper's own errors.
        assert max(rows[label][:2]) < max(verify.PAPER_TABLE1[kind][:2]), (label, rows[label])


def test_verify_image_without_roi_is_one_line_error(tmp_path, capsys):
    assert main(["verify", "--image", str(tmp_path / "paper.tif")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--roi" in err
