"""Editing a saved project (``project.edit_project``) and describing one (``project_summary``).

Frames: the demo test's first 4 frames as 16-bit TIFFs (15 x 12 dots, pitch 22 px).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from _frames import write_tiffs
from napari_paperstrain.engine import Parameters, setup_first_frame, synth
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.project import (
    CONTROL_DECIMALS,
    NEVER_RUN,
    STALE,
    ProjectError,
    edit_project,
    estimate_parameters,
    load_project,
    new_project,
    project_summary,
    results_status,
    run_project,
    save_project,
    set_parameters,
)

PARAMS = Parameters(dot_mm=0.25)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    seq = synth.demo_sequence(n_frames=4)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _project(sequence, tmp_path, corrections=None):
    seq, frames = sequence
    return save_project(new_project(frames, seq.corners, PARAMS, corrections, tmp_path / "p.json"))


def test_parameters_are_checked_as_a_project_file_checks_them():
    assert set_parameters(PARAMS, {"base_m": 3, "res_px_per_mm": 22.0}) == Parameters(
        res_px_per_mm=22.0, dot_mm=0.25, base_m=3
    )
    assert set_parameters(PARAMS, {"dot_mm": None}).dot_mm is None
    for values, message in [
        ({"base_m": "3"}, 'parameter base_m="3": Input should be a valid integer'),
        ({"base_m": True}, "parameter base_m=true: Input should be a valid integer"),
        ({"pitch_mm": float("nan")}, "give finite numbers"),
        ({"pitch_mm": 0}, "pitch_mm (--pitch-mm) must be a number from"),
        ({"dots": 1}, "parameter 'dots' does not exist"),
    ]:
        with pytest.raises(ProjectError) as exc:
            set_parameters(PARAMS, values)
        assert message in str(exc.value) and "\n" not in str(exc.value), str(exc.value)


def test_an_roi_on_other_dots_drops_no_correction_silently(sequence, tmp_path):
    seq, _ = sequence
    p = _project(sequence, tmp_path, Corrections(deleted=((5, 6),)))
    before = p.path.read_bytes()
    pitch = 22.0  # the demo's RES at a 1 mm pitch, px
    # Half a pixel off: the same dots, the correction kept.
    report = edit_project(p.path, roi_corners=seq.corners + 0.5)
    assert report.changed == ("ROI",) and load_project(p.path).corrections().deleted == ((5, 6),)
    # One pitch inwards: node (5, 6) is another dot now; refused, the file as it was.
    moved = seq.corners + pitch * np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]])
    before = p.path.read_bytes()
    with pytest.raises(ProjectError, match="lies on other dots than the old one"):
        edit_project(p.path, roi_corners=moved)
    assert p.path.read_bytes() == before
    report = edit_project(p.path, roi_corners=moved, reset_corrections=True)
    assert set(report.changed) == {"ROI", "corrections"}
    assert load_project(p.path).corrections() == Corrections()


def test_estimate_fills_in_what_napari_would_show(sequence, tmp_path):
    seq = sequence[0]
    p = _project(sequence, tmp_path)
    image = read_frame(p.frame_paths()[0])
    first = setup_first_frame(image, seq.corners, PARAMS)
    exact = estimate_parameters(image, seq.corners, PARAMS)
    assert (exact.res_px_per_mm, exact.dot_mm) == (first.res_px_per_mm, first.dot_mm)
    assert exact.threshold == first.threshold
    edit_project(p.path, estimate=True)
    shown = load_project(p.path).parameters()
    for name, decimals in CONTROL_DECIMALS.items():
        value = getattr(shown, name)
        assert value == round(value, decimals), name
    # Rounded by at most half the last decimal (RES 22.008 here).
    assert abs(shown.res_px_per_mm - first.res_px_per_mm) <= 0.0005
    assert shown.dot_mm == 0.25 and shown.base_m == PARAMS.base_m


def test_the_summary_says_why_results_are_stale(sequence, tmp_path):
    p = _project(sequence, tmp_path)
    assert results_status(load_project(p.path))[0] == NEVER_RUN
    run_project(p.path)
    edit_project(p.path, params={"base_m": 3})
    state, why = results_status(load_project(p.path))
    assert state == STALE and "parameters" in why
    done = p.path.with_name("p.results") / "done.json"
    record = json.loads(done.read_text())
    done.write_text(json.dumps({**record, "engine_version": "0.0.1"}))
    state, why = results_status(load_project(p.path))
    assert state == STALE and why.startswith("results computed by engine 0.0.1, this is ")
    (done.parent / "strain.csv").write_text("damaged")
    state, why = results_status(load_project(p.path))
    assert (state, why) == (STALE, "results in p.results are incomplete or damaged")
    s = project_summary(p.path)
    assert s["frames"]["count"] == 4 and s["parameters"]["base_m"] == 3
    json.dumps(s)  # JSON-ready
