"""Projects: save an annotated analysis in one JSON file, open it again, rerun it headless.

A :class:`Project` (a pydantic model, schema in :mod:`._project_schema`) is both the saved
state and the file, as in btrack: napari's Save/Open, ``paperstrain run`` and ``paperstrain
batch`` read one schema. Frame paths below the project's folder are stored relative to it
(POSIX separators), so a folder holding the project file and its frames can be moved;
other frames are stored absolute. Each frame records its size, mtime and SHA-256: a frame
changed since the project was saved gives a :class:`FrameChangedWarning` (the user may
have re-exported the same pixels), a missing frame a :class:`ProjectError`.

Results never go inside the JSON: :func:`run_project` writes them beside the project file,
in ``<stem>.results/`` (:func:`results_dir`), as a whole (:mod:`._results_dir`), with a
``done.json`` recording :meth:`Project.analysis_key` so that a rerun can skip them.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath

import numpy as np

from . import __version__
from ._project_schema import (
    SCHEMA_VERSION,
    CorrectionsRecord,
    FrameChangedWarning,
    FrameRecord,
    Project,
    ProjectError,
    file_sha256,
    format_project,
    parse_project,
    stored_path,
)
from ._results_dir import (
    DONE_FILE,
    check_replaceable,
    default_mode,
    read_done,
    replace_dir,
    write_done,
)
from .engine.frames import list_frames, open_sequence
from .engine.grid import Corrections
from .engine.params import Parameters
from .engine.pipeline import Analysis, iter_analyze
from .engine.results import atomic_write, write_results

__all__ = [
    "DONE_FILE",
    "SCHEMA_VERSION",
    "CorrectionsRecord",
    "FrameChangedWarning",
    "FrameRecord",
    "Project",
    "ProjectError",
    "file_sha256",
    "load_project",
    "new_project",
    "results_current",
    "results_dir",
    "run_project",
    "save_project",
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
) -> Project:
    """A new project (not saved yet) of these frames and annotations; hashes every frame.

    Parameters
    ----------
    frame_paths : folder, file or iterable of files
        As :func:`~.engine.frames.list_frames`: a folder's frames in natural order.
    roi_corners : array-like of shape (4, 2)
        (row, col) of the four corner dots in the first frame.
    params : Parameters
    corrections : Corrections or None
    project_path : str or os.PathLike
        Where it will be saved (its :attr:`Project.path`): frame paths are relative to it.
    notes : str
    machine : dict, optional
        Links to a testing-machine export (free-form).
    """
    path = Path(os.path.abspath(project_path))
    now = _now()
    project = Project(
        frames=[FrameRecord.of(frame, path.parent) for frame in list_frames(frame_paths)],
        roi_corners=np.asarray(roi_corners, float).tolist(),
        params=params,
        corrections_record=CorrectionsRecord.of(corrections),
        machine=machine,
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
    rewrites relative frame paths for it. The returned copy has ``modified`` and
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
        Hash every frame; by default only frames whose size or mtime changed are hashed.

    Raises
    ------
    ProjectError
        One line naming the problem and what to do: missing or unreadable file, bad JSON
        (with line and column), a newer schema, a bad field (named), a missing frame.
    """
    path = Path(os.path.abspath(path))
    try:
        text = path.read_bytes().decode("utf-8")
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


def verify_frames(
    project: Project, base: PathLike | None = None, *, full_hash: bool = False
) -> list[str]:
    """One message per frame changed since the project was saved; ProjectError if missing."""
    where = project.path.name if project.path else "the project"
    changed = []
    for record, path in zip(project.frames, project.frame_paths(base), strict=True):
        name = PurePosixPath(record.path).name
        try:
            st = path.stat()
            if not path.is_file():
                raise IsADirectoryError
            if st.st_size != record.size:
                why = f"size {record.size} -> {st.st_size} bytes"
            # Same size and mtime count as unchanged: hashing every frame of a long RAW
            # sequence on each open would take seconds.
            elif (full_hash or st.st_mtime != record.mtime) and (
                file_sha256(path) != record.sha256
            ):
                why = "content (SHA-256) differs"
            else:
                continue
        except FileNotFoundError:
            raise ProjectError(
                f"frame {name} listed in {where} not found (looked for {path}); move it back "
                "or fix the path in the project"
            ) from None
        except OSError as exc:
            raise ProjectError(
                f"frame {name} listed in {where} cannot be read ({exc.strerror or 'not a file'}"
                f": {path}); fix the path in the project"
            ) from None
        changed.append(
            f"frame {name} listed in {where} changed since the project was saved ({why}); "
            "results may not match the annotations: check the frame or save the project again"
        )
    return changed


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

    Returns
    -------
    Analysis
    """
    target = Path(out_dir) if out_dir is not None else results_dir(path)
    check_replaceable(target)  # before the work, not after it
    project = load_project(path)
    frames = open_sequence(project.frame_paths())  # lazy: one frame in memory at a time
    corners = np.array(project.roi_corners)
    gen = iter_analyze(frames, corners, project.parameters(), project.corrections())
    while True:
        try:
            done, total = next(gen)
        except StopIteration as stop:
            analysis: Analysis = stop.value
            break
        if progress is not None:
            progress(done, total)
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

    def fill(folder: Path) -> None:
        files = write_results(analysis, folder, [p.name for p in frames.paths])
        write_done(folder, record, files.values())

    replace_dir(target, fill)
    return analysis
