"""The project file's schema (version 1), its JSON text, and the frames' fingerprints.

Use it through :mod:`napari_paperstrain.project._store`, which reads, writes and runs projects.

The optional ``rig`` section (:class:`RigRecord`: reference plates, machine log, timing,
specimen) came after the first version-1 files. A file without it loads as before and
keeps its :meth:`Project.analysis_key`, so the version stays 1.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path, PurePosixPath
from types import EllipsisType
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    NonNegativeInt,
    PrivateAttr,
    Tag,
    ValidationError,
    model_validator,
)

from napari_paperstrain import __version__
from napari_paperstrain.engine import Parameters
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.project._view import ViewRecord
from napari_paperstrain.workflow import one_line

__all__ = [
    "SCHEMA_VERSION",
    "CorrectionsRecord",
    "FrameChangedWarning",
    "FrameRecord",
    "LogColumns",
    "Project",
    "ProjectError",
    "RigRecord",
    "file_sha256",
    "format_project",
    "parse_project",
    "stored_path",
]

SCHEMA_VERSION = 1
_CHUNK = 1 << 20
PathLike = str | os.PathLike[str]
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)
Point = tuple[float, float]
Positive = Annotated[float, Field(gt=0)]


def file_sha256(path: PathLike) -> str:
    """SHA-256 hex digest of a file, streamed in 1 MiB chunks (RAW frames run to tens of MB)."""
    digest = hashlib.sha256()
    buf = bytearray(_CHUNK)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buf):
            digest.update(view[:n])
    return digest.hexdigest()


def stored_path(frame: Path, folder: Path) -> str:
    # abspath, not resolve: a symlinked frames folder below the project stays relative.
    frame, folder = Path(os.path.abspath(frame)), Path(os.path.abspath(folder))
    return (frame.relative_to(folder) if frame.is_relative_to(folder) else frame).as_posix()


class ProjectError(ValueError):
    """A project file cannot be used; the message is one line: file, problem, remedy."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


class FrameChangedWarning(UserWarning):
    """A frame's size or content differs from what the project recorded."""


class FrameRecord(BaseModel):
    """One frame file: ``path`` as stored, ``size`` (bytes), ``mtime`` (s), ``sha256``."""

    model_config = _STRICT
    path: str = Field(min_length=1, pattern=r"^[^\x00]+$")  # the OS rejects a NUL in a path
    size: NonNegativeInt
    mtime: float
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")

    @classmethod
    def of(cls, path: Path, folder: Path) -> FrameRecord:
        """The record of frame file ``path`` in a project saved in ``folder``."""
        st = path.stat()
        return cls(
            path=stored_path(path, folder),
            size=st.st_size,
            mtime=st.st_mtime,
            sha256=file_sha256(path),
        )


class CorrectionsRecord(BaseModel):
    """:class:`~.engine.grid.Corrections` as JSON lists ``[r, c]`` and ``[r, c, y, x]``."""

    model_config = _STRICT
    deleted: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()
    forced: tuple[tuple[NonNegativeInt, NonNegativeInt, float, float], ...] = ()

    @model_validator(mode="after")
    def _one_per_node(self) -> CorrectionsRecord:
        Corrections(self.deleted, self.forced)  # raises on a node corrected twice
        return self

    @classmethod
    def of(cls, corrections: Corrections | None) -> CorrectionsRecord:
        """The record of engine corrections (None: no corrections)."""
        c = corrections or Corrections()
        return cls(deleted=c.deleted, forced=c.forced)


_Column = Annotated[str, Field(min_length=1)] | NonNegativeInt
_Corners = Annotated[int, Field(ge=2)]


def _region_kind(value: Any) -> str:
    # Tagged, so that a bad region's error names the form it was meant as (box[3]), not
    # every member of the union.
    first = value[0] if isinstance(value, list | tuple) and value else None
    return "vertices" if isinstance(first, list | tuple) else "box"


#: A plate region: (r0, c0, r1, c1), or four (row, col) vertices.
_Region = Annotated[
    Annotated[tuple[float, float, float, float], Tag("box")]
    | Annotated[tuple[Point, Point, Point, Point], Tag("vertices")],
    Discriminator(_region_kind),
]


class LogColumns(BaseModel):
    """The machine log's time, force and crosshead columns, by name or 0-based index."""

    model_config = _STRICT
    time: _Column
    force: _Column
    crosshead: _Column


class RigRecord(BaseModel):
    """Reference plates, machine log, timing and specimen: ``analyze``'s rig flags.

    Each field is one flag of ``paperstrain analyze`` (:mod:`.._rig_options`), None where
    the flag is not given; ``paperstrain run`` applies them as ``analyze`` would.

    Attributes
    ----------
    fixed_plate, moving_plate : (r0, c0, r1, c1) or four (row, col) vertices, or None
    plate_pattern : (rows, cols) or None
        Inner corners of the chessboard (None: the largest board in each region).
    plate_motion : {'rigid', 'similarity', 'affine'}
    plate_square_mm : float or None
    machine_log : FrameRecord or None
        The export's path (relative to the project's folder when below it), size, mtime
        and SHA-256, checked on load as the frames are.
    log_columns : LogColumns or None
    frame_interval_s : float or None
        None: the frames' EXIF capture times.
    time_shift_s : float or None
        None: found from the moving plate.
    log_segment : {'first', 'last'} or None
        ``--log-segment``: the run kept of a log whose time runs backwards (None: refused).
    width_mm, thickness_mm, clamp_length_mm : float or None
        None: the log's header.
    """

    model_config = _STRICT
    fixed_plate: _Region | None = None
    moving_plate: _Region | None = None
    plate_pattern: tuple[_Corners, _Corners] | None = None
    plate_motion: Literal["rigid", "similarity", "affine"] = "rigid"
    plate_square_mm: Positive | None = None
    machine_log: FrameRecord | None = None
    log_columns: LogColumns | None = None
    frame_interval_s: Positive | None = None
    time_shift_s: float | None = None
    log_segment: Literal["first", "last"] | None = None
    width_mm: Positive | None = None
    thickness_mm: Positive | None = None
    clamp_length_mm: Positive | None = None


class Project(BaseModel):
    """The saved state of an analysis.

    Immutable: change it with :meth:`updated`, write it with
    :func:`~napari_paperstrain.project._store.save_project`. The file's ``parameters`` and
    ``corrections`` keys are the attributes ``params`` and ``corrections_record``, so that
    :meth:`parameters` and :meth:`corrections` can return the engine's objects.
    """

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        frozen=True,
        validate_by_name=True,
        validate_by_alias=True,
        serialize_by_alias=True,
    )
    schema_version: Literal[1] = SCHEMA_VERSION
    engine_version: str = __version__
    frames: tuple[FrameRecord, ...] = Field(min_length=1)
    roi_corners: tuple[Point, Point, Point, Point]
    #: Every field of :class:`~.engine.Parameters`, checked by its ``__post_init__``.
    params: Parameters = Field(alias="parameters")
    corrections_record: CorrectionsRecord = Field(
        default_factory=CorrectionsRecord, alias="corrections"
    )
    #: Free-form links to testing-machine data, e.g. ``{"path": ..., "columns": {...}}``,
    #: kept as written and never applied (the first version-1 files had only this).
    machine: dict[str, Any] | None = None
    #: The plates and machine log that ``paperstrain run`` applies.
    rig: RigRecord | None = None
    #: Display settings of napari (not part of the results: see :mod:`._project_view`).
    view: ViewRecord | None = None
    notes: str = ""
    created: datetime
    modified: datetime
    _path: Path | None = PrivateAttr(default=None)

    @property
    def path(self) -> Path | None:
        """The file this project was loaded from or saved to (absolute), if any."""
        return self._path

    def parameters(self) -> Parameters:
        """The engine parameters."""
        return self.params

    def corrections(self) -> Corrections:
        """The manual grid corrections as the engine's object."""
        return Corrections(self.corrections_record.deleted, self.corrections_record.forced)

    def resolve(self, stored: str, base: str | os.PathLike[str] | None = None) -> Path:
        """A stored path (a frame's, or a machine export's) resolved against ``base``.

        ``base`` defaults to the project file's folder.
        """
        p = Path(stored)
        if p.is_absolute():
            return p
        if base is None:
            if self._path is None:
                raise ProjectError("the project has no file yet: save it or give a base folder")
            base = self._path.parent
        return Path(base) / p

    def frame_paths(self, base: str | os.PathLike[str] | None = None) -> list[Path]:
        """The frame files, resolved against ``base`` (default: the project's folder)."""
        return [self.resolve(f.path, base) for f in self.frames]

    def analysis_key(self) -> str:
        """SHA-256 of what determines the results, to tell whether results are current.

        Frame names and contents, corners, parameters, corrections, the running engine
        version and the ``rig`` section (its log by name and content, as the frames).
        Notes, timestamps, free-form machine links and folders are left out, so editing
        the notes or moving the project's folder keeps its results current.
        """
        data = self.model_dump(mode="json", include={"roi_corners", "params"})
        data["corrections"] = self.model_dump(mode="json")["corrections"]
        data["frames"] = [(PurePosixPath(f.path).name, f.size, f.sha256) for f in self.frames]
        data["engine"] = __version__
        if self.rig is not None:  # only then: a project without one keeps its old key
            rig = self.rig.model_dump(mode="json")
            if (log := self.rig.machine_log) is not None:
                rig["machine_log"] = (PurePosixPath(log.path).name, log.size, log.sha256)
            data["rig"] = rig
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def updated(
        self,
        *,
        roi_corners: Iterable[Point] | None = None,
        params: Parameters | None = None,
        corrections: Corrections | None = None,
        notes: str | None = None,
        machine: dict[str, Any] | None = None,
        rig: RigRecord | EllipsisType | None = ...,
        view: ViewRecord | None = None,
    ) -> Project:
        """A validated copy with the given parts replaced (``None`` keeps a part).

        ``rig`` is kept by ``...`` (the default) and removed by None.
        """
        data = self.model_dump()  # by alias: "parameters", "corrections"
        if roi_corners is not None:
            data["roi_corners"] = np.asarray(roi_corners, float).tolist()
        if params is not None:
            data["parameters"] = params
        if corrections is not None:
            data["corrections"] = CorrectionsRecord.of(corrections)
        data.update({k: v for k, v in (("notes", notes), ("machine", machine)) if v is not None})
        if rig is not ...:
            data["rig"] = rig
        if view is not None:
            data["view"] = view
        out = Project.model_validate(data)
        out._path = self._path
        return out


def _json(value: Any, indent: str = "") -> str:
    # indent=2, but lists of numbers or strings on one line: corners and corrections stay
    # readable when the file is opened in a text editor.
    inner = indent + "  "
    if isinstance(value, dict) and value:
        items = (f"{inner}{json.dumps(k)}: {_json(v, inner)}" for k, v in value.items())
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and any(isinstance(v, dict | list) and v for v in value):
        return "[\n" + ",\n".join(inner + _json(v, inner) for v in value) + f"\n{indent}]"
    return json.dumps(value, ensure_ascii=False, separators=(", ", ": "))


def format_project(project: Project) -> str:
    """The JSON text of a project file."""
    return _json(project.model_dump(mode="json")) + "\n"


def _schema_problem(exc: ValidationError) -> str:
    err = exc.errors()[0]
    if err["type"] == "json_invalid":  # what json.loads accepts but pydantic not (surrogates)
        return f"is not valid JSON ({err['msg'].removeprefix('Invalid JSON: ')})"
    field = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in err["loc"]).lstrip(".")
    more = f" (and {exc.error_count() - 1} more problems)" if exc.error_count() > 1 else ""
    msg = err["msg"].removeprefix("Value error, ")
    return f"has a bad field {field or '(top level)'}: {msg}{more}"


def parse_project(text: str, where: str) -> Project:
    """Validate a project file's text; ``where`` names the file in error messages.

    Raises
    ------
    ProjectError
        Bad JSON (with line and column), not an object, a newer schema, a bad field (named).
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProjectError(
            f"project file {where} is not valid JSON: {exc.msg} at line {exc.lineno}, column "
            f"{exc.colno}; fix it in a text editor or restore a backup"
        ) from None
    except RecursionError:
        raise ProjectError(f"project file {where} is nested too deeply to be a project") from None
    except ValueError as exc:  # e.g. an integer of over 4300 digits
        raise ProjectError(
            f"project file {where} is not a valid project ({one_line(exc)}); fix it in a "
            "text editor or restore a backup"
        ) from None
    if not isinstance(data, dict):
        raise ProjectError(
            f"project file {where} holds a JSON {type(data).__name__}, not a project object"
        )
    version = data.get("schema_version")
    # Checked before the schema: a newer file may fail it in ways that would mislead.
    if isinstance(version, int) and not isinstance(version, bool) and version > SCHEMA_VERSION:
        raise ProjectError(
            f"project file {where} was written by a newer napari-paperstrain (schema "
            f"{version}, this version reads up to {SCHEMA_VERSION}); upgrade the plugin"
        )
    try:
        # Strict JSON mode: no "2" for 2, no true for 1, but JSON arrays for tuples.
        return Project.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise ProjectError(
            f"project file {where} {_schema_problem(exc)}; fix it or save the project again"
        ) from None
