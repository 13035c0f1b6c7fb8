"""``paperstrain verify``: Table 1 of the paper, on generated paper or on a photograph."""

from __future__ import annotations

import numpy as np
import tifffile

import napari_paperstrain.engine.synth._verify as verify
from napari_paperstrain.cli import main
from napari_paperstrain.engine import synth


def _rows(text: str) -> dict[str, list[float]]:
    """The printed table's numbers by sequence label (after the two header lines)."""
    rows = {}
    for line in text.splitlines():
        label, numbers = line[:34].strip(), line[34:].split()
        if label and numbers and numbers[0].replace(".", "", 1).isdigit():
            rows[label] = [float(v) for v in numbers if "/" not in v]
    return rows


def test_verify_prints_and_writes_table1_below_the_papers_errors(tmp_path, capsys):
    assert main(["verify", "--frames", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    table = (tmp_path / "table1.txt").read_text()
    assert table.strip() in out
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


def test_verify_moves_a_given_photograph(tmp_path, capsys):
    seq = synth.demo_sequence(n_frames=1)
    image = tmp_path / "paper.tif"
    tifffile.imwrite(image, np.round(seq.frames[0] * 65535).astype(np.uint16))
    roi = ",".join(f"{v:.2f}" for v in np.asarray(seq.corners).ravel())
    assert main(["verify", "--image", str(image), "--roi", roi, "--frames", "3"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert set(rows) == {label for label, _, _ in verify.CASES}
    for label, kind, _ in verify.CASES:
        # A real paper's texture and fibres: still better than the paper's own errors.
        assert max(rows[label][:2]) < max(verify.PAPER_TABLE1[kind][:2]), (label, rows[label])


def test_verify_image_without_roi_is_one_line_error(tmp_path, capsys):
    assert main(["verify", "--image", str(tmp_path / "paper.tif")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--roi" in err
