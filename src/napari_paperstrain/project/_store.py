"""Projects: save an annotated analysis in one JSON file, open it again, rerun it headless.

A :class:`Project` (a pydantic model, schema in :mod:`._project_schema`) is both the saved
state and the file, as in btrack: napari's Save/Open, ``paperstrain run`` and ``paperstrain
batch`` read one schema. Frame paths below the project's folder are stored relative to it
(POSIX separators), so a folder holding the project file and its frames can be moved;
other frames are stored absolute. Each frame records its size, mtime and SHA-256: a frame
changed since the project was saved gives a :class:`FrameChangedWarning` (the user may
have re-exported the same pixels), a missing frame a :class:`ProjectError`. The machine
log of the ``rig`` section (reference plates and testing machine, :class:`RigRecord`) is
stored and checked the same way, and ``paperstrain run`` applies that section exactly as
``paperstrain analyze`` applies the same flags (:func:`~._rig_options.apply_rig`).

Results never go inside the JSON: :func:`run_project` writes them beside the project file,
in ``<stem>.results/`` (:func:`results_dir`; with the plate and machine files when the
project has a rig), as a whole (:mod:`._results_dir`), with a
``done.json`` recording :meth:`Project.analysis_key` so that a rerun can skip them.
"""

from __future__ import annotations

import csv
import os
import warnings
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from napari_paperstrain import __version__
from napari_paperstrain.engine import (
    Analysis,
    Parameters,
    Tracks,
    measure,
    setup_first_frame,
)
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import (
    atomic_write,
    list_frames,
    open_sequence,
    read_frame,
    read_tracking,
)
from napari_paperstrain.engine.rig import RigResult
from napari_paperstrain.project._files import verify_frames
from napari_paperstrain.project._rig import rig_options, rig_record
from napari_paperstrain.project._schema import (
    SCHEMA_VERSION,
    CorrectionsRecord,
    FrameChangedWarning,
    FrameRecord,
    Project,
    ProjectError,
    RigRecord,
    file_sha256,
    format_project,
    parse_project,
    stored_path,
)
from napari_paperstrain.workflow import (
    OutputOptions,
    RunResult,
    check_rig_inputs,
    check_target,
    default_mode,
    one_line,
    read_done,
    replace_dir,
    run_analysis,
    write_done,
    write_run,
)

__all__ = [
    "SCHEMA_VERSION",
    "CorrectionsRecord",
    "FrameChangedWarning",
    "FrameRecord",
    "Project",
    "ProjectError",
    "RigRecord",
    "file_sha256",
    "load_project",
    "load_results",
    "new_project",
    "results_current",
    "results_dir",
    "rig_options",
    "rig_record",
    "run_project",
    "save_project",
    "save_results",
    "verify_frames",
]

PathLike = str | os.PathLike[str]


def _now() -> datetime:
    return datetime.now(UTC).replace(microsecond=0)


def new_project(
    frame_paths: PathLike | Iterable[PathLike],
    roi_corners: Iterable[tuple[float, float]],
    params: Parameters,
    corrections: Corrections | None,
    project_path: PathLike,
    *,
    notes: str = "",
    machine: dict | None = None,
    rig: RigRecord | None = None,
) -> Project:
    """A new project (not saved yet) of these frames and annotations; hashes every frame.

    Parameters
    ----------
    frame_paths : folder, file or iterable of files
        As :func:`~.engine.io.list_frames`: a folder's frames in natural order.
    roi_corners : array-like of shape (4, 2)
        (row, col) of the four corner dots in the first frame.
    params : Parameters
    corrections : Corrections or None
    project_path : str or os.PathLike
        Where it will be saved (its :attr:`Project.path`): frame paths are relative to it.
    notes : str
    machine : dict, optional
        Links to a testing-machine export (free-form, never applied).
    rig : RigRecord, optional
        Plates and machine log, applied by :func:`run_project` (:func:`rig_record`).
    """
    path = Path(os.path.abspath(project_path))
    now = _now()
    project = Project(
        frames=[FrameRecord.of(frame, path.parent) for frame in list_frames(frame_paths)],
        roi_corners=np.asarray(roi_corners, float).tolist(),
        params=params,
        corrections_record=CorrectionsRecord.of(corrections),
        machine=machine,
        rig=rig,
        notes=notes,
        created=now,
        modified=now,
    )
    project._path = path
    return project


def save_project(project: Project, path: PathLike | None = None) -> Project:
    """Write ``project`` to ``path`` (default: its own) atomically; return what was written.

    A temporary file in the same folder is written, fsynced and renamed over the old one,
    so the previous version stays whole if anything fails. Saving into another folder
    rewrites relative frame (and machine log) paths for it. The returned copy has ``modified`` and
    ``engine_version`` updated and ``path`` set; ``project`` itself is unchanged.
    """
    if path is None and project.path is None:
        raise ProjectError("the project has no file yet; give a path to save it to")
    target = Path(os.path.abspath(path if path is not None else project.path))
    frames = project.frames
    if project.path is not None and project.path.parent != target.parent:
        frames = tuple(
            f.model_copy(update={"path": stored_path(p, target.parent)})
            for f, p in zip(project.frames, project.frame_paths(), strict=True)
        )
    update = {"frames": frames, "modified": _now(), "engine_version": __version__}
    rig = project.rig
    if rig is not None and rig.machine_log is not None and frames is not project.frames:
        log = project.resolve(rig.machine_log.path)
        moved = rig.machine_log.model_copy(update={"path": stored_path(log, target.parent)})
        update["rig"] = rig.model_copy(update={"machine_log": moved})
    saved = project.model_copy(update=update)
    mode = target.stat().st_mode & 0o7777 if target.exists() else default_mode()
    atomic_write(target, format_project(saved).encode())
    os.chmod(target, mode)  # the temporary file was private (0o600)
    saved._path = target
    return saved


def load_project(path: PathLike, *, check_frames: bool = True, full_hash: bool = False) -> Project:
    """Read and validate a project file.

    Parameters
    ----------
    path : str or os.PathLike
    check_frames : bool
        Check that every frame exists (else ProjectError) and is unchanged: each changed
        frame gives a :class:`FrameChangedWarning` through :func:`warnings.warn` (catch
        them with :func:`warnings.catch_warnings`, or call :func:`verify_frames` yourself).
    full_hash : bool
        Hash every frame; by default a frame's digest is remembered against its inode, size,
        mtime and ctime, and hashed again only when one of them changed.

    Raises
    ------
    ProjectError
        One line naming the problem and what to do: missing or unreadable file, bad JSON
        (with line and column), a newer schema, a bad field (named), a missing frame.
    """
    path = Path(os.path.abspath(path))
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a BOM, as some editors save
    except FileNotFoundError:
        raise ProjectError(f"project file {path} not found; check the path") from None
    except UnicodeDecodeError as exc:
        raise ProjectError(
            f"project file {path} is not UTF-8 text (byte {exc.start}); is it a project file?"
        ) from None
    except OSError as exc:
        raise ProjectError(f"cannot read project file {path}: {exc.strerror or exc}") from None
    project = parse_project(text, str(path))
    project._path = path
    if check_frames:
        for message in verify_frames(project, full_hash=full_hash):
            warnings.warn(message, FrameChangedWarning, stacklevel=2)
    return project


def results_dir(project_path: PathLike) -> Path:
    """``<stem>.results/`` beside the project file: where :func:`run_project` writes."""
    p = Path(os.path.abspath(project_path))
    return p.with_name(f"{p.stem}.results")


def results_current(project_path: PathLike, out_dir: PathLike | None = None) -> bool:
    """Whether ``out_dir`` (default :func:`results_dir`) holds complete, current results.

    True when its ``done.json`` records the project's :meth:`Project.analysis_key`, every
    result file it lists is there with its size, and no frame has changed.
    """
    done = read_done(Path(out_dir) if out_dir is not None else results_dir(project_path))
    if done is None:
        return False
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FrameChangedWarning)
            project = load_project(project_path)
    except ProjectError:
        return False
    changed = any(issubclass(w.category, FrameChangedWarning) for w in caught)
    return not changed and done.get("project_hash") == project.analysis_key()


def run_project(
    path: PathLike,
    out_dir: PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    outputs: OutputOptions | None = None,
) -> Analysis:
    """Rerun a saved project and write its results as a whole.

    Parameters
    ----------
    path : str or os.PathLike
        The project file.
    out_dir : str or os.PathLike, optional
        The results folder (default :func:`results_dir`). An existing one is replaced once
        the new results are complete, and only if it holds nothing but result files.
    progress : callable, optional
        ``progress(frames_done, n_frames)`` after each frame.
    outputs : OutputOptions, optional
        Noise floor, gauges and exports (``paperstrain run --export``).

    Returns
    -------
    Analysis
    """
    target = Path(out_dir) if out_dir is not None else results_dir(path)
    check_target(target)  # before the work, not after it
    project = load_project(path)
    frames = open_sequence(project.frame_paths())  # lazy: one frame in memory at a time
    corners = np.array(project.roi_corners)
    options = rig_options(project)
    log = check_rig_inputs(options, len(frames))  # before the work, as the target
    run = run_analysis(
        frames,
        corners,
        project.parameters(),
        corrections=project.corrections(),
        rig=options,
        log=log,
        progress=progress,
    )
    analysis, rig = run.analysis, run.rig
    save_results(project, analysis, target, rig, outputs)
    return analysis


def save_results(
    project: Project,
    analysis: Analysis,
    out_dir: PathLike | None = None,
    rig: RigResult | None = None,
    outputs: OutputOptions | None = None,
) -> Path:
    """Write the results of ``analysis`` of a saved ``project`` as a whole; return the folder.

    The result files of :func:`~.engine.io.write_results`, those of
    :func:`~._machine_results.write_machine_results` for ``rig``, and a ``done.json``
    recording :meth:`Project.analysis_key`: what ``paperstrain run`` writes, and what
    napari's "Save project" writes for the analysis on screen.

    Parameters
    ----------
    project : Project
        As saved (its :attr:`Project.path` is set).
    analysis : Analysis
        Computed from the project's frames, corners, parameters and corrections.
    out_dir : str or os.PathLike, optional
        The results folder (default :func:`results_dir`); replaced only if it holds
        nothing but result files (else ValueError).
    rig : RigResult, optional
        The project's rig section applied to ``analysis`` (:func:`~._rig_options.apply_rig`);
        needed when that section applies, else the files would be recorded as current
        without the plate and machine results.
    outputs : OutputOptions, optional
        Noise floor, gauges and exports (:func:`~napari_paperstrain.workflow.write_outputs`).
    """
    if project.path is None:
        raise ProjectError("save the project before its results: they go beside it")
    options = rig_options(project)
    if (rig is not None) != (options is not None and options.applies()):
        raise ProjectError(
            "results of a project with plates or a machine log need the rig applied, and "
            "only those: apply the project's plates (or remove them) before saving results"
        )
    target = Path(out_dir) if out_dir is not None else results_dir(project.path)
    nu0 = float(analysis.fit.intercept)
    record = {
        "project_hash": project.analysis_key(),
        "project": str(project.path),
        "engine_version": __version__,
        "finished": _now().isoformat(),
        "frames": analysis.n_frames,
        "markers": int(analysis.valid[0].sum()),
        "nu0": nu0 if np.isfinite(nu0) else None,
    }
    names = [p.name for p in project.frame_paths()]

    def fill(folder: Path) -> None:
        run = RunResult(analysis, rig)
        files = write_run(folder, run, names, quiet=True, command="run", outputs=outputs)
        write_done(folder, record, dict.fromkeys(files))

    replace_dir(target, fill)
    return target


def load_results(project: Project, out_dir: PathLike | None = None) -> Analysis | None:
    """The analysis held in a project's current results folder, or None if not current.

    Tracked positions, validity, dot strengths and the tracking report (flags, gaps,
    re-registered frames, break) are read back from the files; the first-frame setup and
    every strain are recomputed from them by the engine, so the result equals the
    analysis that wrote the folder (the strength of lost markers, which no file records,
    is NaN).

    Raises
    ------
    ProjectError
        The folder is current but its files do not fit the project's grid.
    """
    if project.path is None or not results_current(project.path, out_dir):
        return None
    folder = Path(out_dir) if out_dir is not None else results_dir(project.path)
    with np.load(folder / "fields.npz") as fields:
        positions, valid = fields["positions_px"], fields["valid"]
        # Folders written before the subset correlation hold neither.
        zncc = fields["zncc"] if "zncc" in fields.files else None
        sigma_px = fields["sigma_px"] if "sigma_px" in fields.files else None
    params, corrections = project.parameters(), project.corrections()
    frame0 = read_frame(project.frame_paths()[0], "auto")  # the route run_project takes
    first = setup_first_frame(frame0, np.array(project.roi_corners), params, corrections)
    if positions.shape != (len(project.frames), *first.assignment.valid.shape, 2):
        raise ProjectError(
            f"results folder {folder} holds positions of shape {positions.shape}, which do not "
            "fit the project's frames and grid; run the project again"
        )
    strength = _read_strength(folder / "markers.csv", valid.shape)
    try:  # the flags, gaps and re-registrations: written again byte for byte
        report = read_tracking(folder, valid.shape)
    except ValueError as exc:
        raise ProjectError(f"results folder {folder}: {exc}; run the project again") from None
    tracks = Tracks(first, params, positions, valid, strength, corrections, report, zncc, sigma_px)
    return measure(tracks)


def _read_strength(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    # markers.csv writes repr() floats, so float() gives back the very same numbers.
    strength = np.full(shape, np.nan)
    reader = None
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            for row in reader:
                # A damaged line may still parse where it is read: its field count and
                # every number-only column are checked (the correlation's columns are
                # optional, folders written before them hold neither).
                if None in row or None in row.values():
                    raise ValueError(f"{len(reader.fieldnames)} fields expected")
                for name in ("zncc", "sigma_px"):
                    if row.get(name):
                        float(row[name])
                if row["strength"]:
                    index = int(row["frame"]), int(row["grid_row"]), int(row["grid_col"])
                    strength[index] = float(row["strength"])
    except (OSError, csv.Error, KeyError, TypeError, ValueError, IndexError) as exc:
        where = f" at line {reader.line_num}" if reader is not None else ""
        raise ProjectError(
            f"results file {path} cannot be read{where} ({type(exc).__name__}: "
            f"{one_line(exc)}); run the project again"
        ) from None
    return strength
