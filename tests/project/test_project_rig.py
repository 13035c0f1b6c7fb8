"""The project's rig section holds every plate and machine option, and gives them back."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import tifffile

from napari_paperstrain.engine import Parameters
from napari_paperstrain.project import (
    RigRecord,
    load_project,
    new_project,
    rig_options,
    rig_record,
    save_project,
)
from napari_paperstrain.workflow import RigOptions


def _every_option_set(log: Path) -> RigOptions:
    """Options with no field at its default, so a field the section drops shows."""
    return RigOptions(
        fixed_region=(10.0, 20.0, 110.0, 220.0),
        moving_region=((300.0, 20.0), (300.0, 220.0), (400.0, 220.0), (400.0, 20.0)),
        pattern=(7, 5),
        motion="affine",
        square_mm=2.5,
        log_path=log,
        log_columns={"time": "Time [s]", "force": 1, "crosshead": "Crosshead [mm]"},
        frame_interval_s=0.5,
        time_shift_s=-1.25,
        log_segment="last",
        width_mm=15.0,
        thickness_mm=0.1,
        clamp_length_mm=100.0,
    )


def test_every_rig_option_survives_a_saved_project(tmp_path):
    assert all(
        getattr(_every_option_set(tmp_path / "m.csv"), f.name) != f.default
        for f in dataclasses.fields(RigOptions)
    )
    frame = tmp_path / "f.tif"
    tifffile.imwrite(frame, (np.arange(64, dtype=np.uint16) * 1000).reshape(8, 8))
    log = tmp_path / "m.csv"
    log.write_text("Time [s],Force [N],Crosshead [mm]\n0,0,0\n1,1,1\n")
    options = _every_option_set(log)
    path = tmp_path / "p.paperstrain.json"
    corners = [(1, 1), (1, 6), (6, 6), (6, 1)]
    project = new_project(
        [frame], corners, Parameters(), None, path, rig=rig_record(options, tmp_path)
    )
    save_project(project, path)

    back = rig_options(load_project(path))

    assert back is not None
    for field in dataclasses.fields(RigOptions):
        ours, theirs = getattr(options, field.name), getattr(back, field.name)
        if field.name == "log_path":
            assert Path(theirs).resolve() == log.resolve()
        else:
            assert np.array_equal(
                np.asarray(theirs, dtype=object), np.asarray(ours, dtype=object)
            ), field.name


def test_rig_section_has_one_field_per_option():
    """A field added to RigOptions and not to RigRecord (or back) fails here."""
    renamed = {"fixed_region", "moving_region", "pattern", "motion", "square_mm", "log_path"}
    options = {f.name for f in dataclasses.fields(RigOptions)}
    record = set(RigRecord.model_fields)
    assert len(options) == len(record)
    assert options - renamed == record - {
        "fixed_plate", "moving_plate", "plate_pattern", "plate_motion", "plate_square_mm",
        "machine_log",
    }  # fmt: skip
