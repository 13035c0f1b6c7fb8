"""A project's ``rig`` section to and from the options of ``paperstrain analyze``.

The section (:class:`~._project_schema.RigRecord`) stores the plates, the machine log and
the timing as :class:`~._cli_machine.RigOptions` hold them, so that ``paperstrain run``,
``paperstrain batch`` and napari apply a saved project through the very function
``analyze`` uses (:func:`~._cli_machine.apply_rig`).
"""

from __future__ import annotations

import os
from pathlib import Path

from ._cli_machine import RigOptions
from ._project_schema import FrameRecord, LogColumns, Project, ProjectError, RigRecord

__all__ = ["rig_options", "rig_record"]


def rig_record(options: RigOptions | None, folder: str | os.PathLike[str]) -> RigRecord | None:
    """The project section of ``options`` for a project saved in ``folder``.

    The machine log, if any, is fingerprinted (size, mtime, SHA-256) and stored relative
    to ``folder`` when below it, as frames are.

    Raises
    ------
    ProjectError
        The machine log cannot be read.
    """
    if options is None:
        return None
    log = None
    if options.log_path is not None:
        path = Path(options.log_path)
        try:
            log = FrameRecord.of(path, Path(folder))
        except FileNotFoundError:
            raise ProjectError(f"machine log {path} not found; check its path") from None
        except OSError as exc:
            raise ProjectError(f"cannot read machine log {path}: {exc.strerror or exc}") from None
    columns = None if options.log_columns is None else LogColumns(**options.log_columns)
    return RigRecord(
        fixed_plate=options.fixed_region,
        moving_plate=options.moving_region,
        plate_pattern=options.pattern,
        plate_motion=options.motion,
        plate_square_mm=options.square_mm,
        machine_log=log,
        log_columns=columns,
        frame_interval_s=options.frame_interval_s,
        time_shift_s=options.time_shift_s,
        width_mm=options.width_mm,
        thickness_mm=options.thickness_mm,
        clamp_length_mm=options.clamp_length_mm,
    )


def rig_options(project: Project, base: str | os.PathLike[str] | None = None) -> RigOptions | None:
    """The options of ``project``'s rig section, its machine log resolved against ``base``.

    ``base`` defaults to the project's folder. None when the project has no rig section.
    """
    r = project.rig
    if r is None:
        return None
    log = None if r.machine_log is None else project.resolve(r.machine_log.path, base)
    return RigOptions(
        fixed_region=r.fixed_plate,
        moving_region=r.moving_plate,
        pattern=r.plate_pattern,
        motion=r.plate_motion,
        square_mm=r.plate_square_mm,
        log_path=log,
        log_columns=None if r.log_columns is None else r.log_columns.model_dump(),
        frame_interval_s=r.frame_interval_s,
        time_shift_s=r.time_shift_s,
        width_mm=r.width_mm,
        thickness_mm=r.thickness_mm,
        clamp_length_mm=r.clamp_length_mm,
    )
