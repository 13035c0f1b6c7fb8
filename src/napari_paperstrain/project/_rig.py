"""A project's ``rig`` section to and from the options of ``paperstrain analyze``.

The section (:class:`~._project_schema.RigRecord`) stores the plates, the machine log and
the timing as :class:`~._rig_options.RigOptions` hold them, so that ``paperstrain run``,
``paperstrain batch`` and napari apply a saved project through the very function
``analyze`` uses (:func:`~._rig_options.apply_rig`).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from napari_paperstrain.project._schema import (
    FrameRecord,
    LogColumns,
    Project,
    ProjectError,
    RigRecord,
)
from napari_paperstrain.workflow import RigOptions

__all__ = ["rig_options", "rig_record"]

# RigOptions field -> RigRecord field where the names differ: the record's are the flags'.
_RECORD_NAME = {
    "fixed_region": "fixed_plate",
    "moving_region": "moving_plate",
    "pattern": "plate_pattern",
    "motion": "plate_motion",
    "square_mm": "plate_square_mm",
}
# The options' fields stored as they are; the log's path and columns are converted.
_PLAIN = tuple(
    f.name for f in dataclasses.fields(RigOptions) if f.name not in ("log_path", "log_columns")
)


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
    plain = {_RECORD_NAME.get(k, k): getattr(options, k) for k in _PLAIN}
    return RigRecord(machine_log=log, log_columns=columns, **plain)


def rig_options(project: Project, base: str | os.PathLike[str] | None = None) -> RigOptions | None:
    """The options of ``project``'s rig section, its machine log resolved against ``base``.

    ``base`` defaults to the project's folder. None when the project has no rig section.
    """
    r = project.rig
    if r is None:
        return None
    log = None if r.machine_log is None else project.resolve(r.machine_log.path, base)
    return RigOptions(
        log_path=log,
        log_columns=None if r.log_columns is None else r.log_columns.model_dump(),
        **{k: getattr(r, _RECORD_NAME.get(k, k)) for k in _PLAIN},
    )
