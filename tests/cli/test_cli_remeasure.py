"""``paperstrain analyze FRAMES --results DIR --base-m M``: strains with another base from the
stored positions, equal to a full run with that base."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tifffile

import napari_paperstrain.engine.synth._plates as sp
from napari_paperstrain.cli import main


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    seq = sp.rig_sequence(np.linspace(0.0, 0.01, 5))
    folder = tmp_path_factory.mktemp("remeasure")
    frames = folder / "frames"
    frames.mkdir()
    for i, frame in enumerate(seq.frames):
        tifffile.imwrite(frames / f"IMG_{i:03d}.tif", np.round(frame * 65535).astype(np.uint16))
    roi = ",".join(f"{v:.2f}" for v in seq.corners.ravel())
    base = ["analyze", str(frames), "--roi", roi, "--res", str(seq.spec.res_px_per_mm),
            "--dot-mm", str(seq.spec.dot_mm), "--quiet"]  # fmt: skip
    for m in (2, 1):
        assert main([*base, "--base-m", str(m), "--out", str(folder / f"m{m}")]) == 0
    return base, folder


def test_remeasuring_with_another_base_equals_a_run_with_it(lab):
    base, folder = lab
    out = folder / "again"
    args = [*base, "--results", str(folder / "m2"), "--base-m", "1", "--out", str(out)]
    assert main(args) == 0
    for name in ("strain.csv", "markers.csv"):
        assert (out / name).read_text() == (folder / "m1" / name).read_text(), name
    with np.load(out / "fields.npz") as a, np.load(folder / "m1" / "fields.npz") as b:
        for key in ("eyy", "exx", "positions_px", "valid", "flags"):
            np.testing.assert_array_equal(a[key], b[key])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["base_m"] == 1
    assert (
        summary["poisson_fit"]
        == json.loads((folder / "m1" / "summary.json").read_text())["poisson_fit"]
    )
    # The same base gives the very same files as the run that tracked them.
    same = folder / "same"
    assert main([*base, "--results", str(folder / "m2"), "--out", str(same)]) == 0
    for name in ("strain.csv", "markers.csv"):
        assert (same / name).read_text() == (folder / "m2" / name).read_text(), name


def test_remeasure_refuses_rig_flags_and_bad_folders(lab, tmp_path, capsys):
    base, folder = lab
    out = str(tmp_path / "o")
    args = [*base, "--results", str(folder / "m2"), "--out", out, "--frame-interval", "1"]
    assert main(args) == 2
    assert "--results measures stored positions again" in capsys.readouterr().err
    assert main([*base, "--results", str(tmp_path), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "cannot read its results" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
