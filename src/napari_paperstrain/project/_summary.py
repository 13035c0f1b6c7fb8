"""What a project holds and whether its results are current, as plain data.

:func:`project_summary` is what ``paperstrain project show`` prints (``--json``: as it is),
:func:`results_status` what ``paperstrain batch --dry-run`` says of each project.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

from napari_paperstrain import __version__
from napari_paperstrain.project._files import verify_frames
from napari_paperstrain.project._schema import Project, ProjectError
from napari_paperstrain.project._store import load_project, results_dir
from napari_paperstrain.workflow import DONE_FILE, read_done

__all__ = ["CURRENT", "NEVER_RUN", "STALE", "project_summary", "results_status"]

PathLike = str | os.PathLike[str]

#: The states of a project's results folder (:func:`results_status`).
CURRENT, STALE, NEVER_RUN = "current", "stale", "never run"


def _frame_check(project: Project) -> tuple[list[str], list[str]]:
    """The names of the frames (and machine log) missing, and one line per changed one."""
    missing = [
        PurePosixPath(r.path).name
        for r, p in zip(project.frames, project.frame_paths(), strict=True)
        if not p.is_file()
    ]
    rig = project.rig
    if rig is not None and rig.machine_log is not None:
        if not project.resolve(rig.machine_log.path).is_file():
            missing.append(PurePosixPath(rig.machine_log.path).name)
    if missing:
        return missing, []
    try:
        return [], verify_frames(project)
    except ProjectError as exc:  # unreadable rather than missing
        return [str(exc)], []


def results_status(project: Project, out_dir: PathLike | None = None) -> tuple[str, str]:
    """Whether a loaded project's results folder is current, and why not.

    Parameters
    ----------
    project : Project
        Loaded from its file (:attr:`Project.path` set).
    out_dir : path-like, optional
        Its results folder (default :func:`~._store.results_dir`).

    Returns
    -------
    state : {"current", "stale", "never run"}
    why : str
        One line: what the results were computed from that the project no longer is.
    """
    if project.path is None:
        raise ProjectError("the project has no file yet; save it first")
    folder = Path(out_dir) if out_dir is not None else results_dir(project.path)
    done = read_done(folder)
    if done is None:
        if (folder / DONE_FILE).exists():
            return STALE, f"results in {folder.name} are incomplete or damaged"
        return NEVER_RUN, f"no results in {folder.name}"
    missing, changed = _frame_check(project)
    if missing:
        return STALE, f"{len(missing)} file(s) missing: {', '.join(missing[:3])}"
    if changed:
        return STALE, changed[0]
    if done.get("project_hash") == project.analysis_key():
        return CURRENT, f"results in {folder.name} match the project"
    if done.get("engine_version") not in (None, __version__):
        return STALE, (
            f"results computed by engine {done['engine_version']}, this is {__version__}"
        )
    return STALE, "the ROI, parameters, corrections, rig or frames changed since the run"


def project_summary(path: PathLike, out_dir: PathLike | None = None) -> dict:
    """A saved project as plain, JSON-ready data: what ``paperstrain project show`` prints.

    Missing and changed frames are reported, not raised: ``show`` is for finding out.

    Returns
    -------
    dict
        ``project``, ``frames`` (``count``, ``first``, ``last``, ``missing``,
        ``changed``), ``roi_corners``, ``parameters``, ``corrections``, ``rig``,
        ``notes``, ``created``, ``modified``, ``engine_version`` and ``results``
        (``folder``, ``state``, ``why``, and ``done``: what ``done.json`` recorded).

    Raises
    ------
    ProjectError
        The file cannot be read or is no valid project.
    """
    project = load_project(path, check_frames=False)
    data = project.model_dump(mode="json")
    missing, changed = _frame_check(project)
    names = [PurePosixPath(f.path).name for f in project.frames]
    folder = Path(out_dir) if out_dir is not None else results_dir(project.path)
    state, why = results_status(project, folder)
    done = read_done(folder) or {}
    return {
        "project": str(project.path),
        "frames": {
            "count": len(names),
            "folder": str(project.frame_paths()[0].parent),
            "first": names[0],
            "last": names[-1],
            "missing": missing,
            "changed": changed,
        },
        "roi_corners": data["roi_corners"],
        "parameters": data["parameters"],
        "corrections": data["corrections"],
        "rig": data["rig"],
        "notes": data["notes"],
        "created": data["created"],
        "modified": data["modified"],
        "engine_version": data["engine_version"],
        "results": {
            "folder": str(folder),
            "state": state,
            "why": why,
            "done": {k: done[k] for k in ("finished", "frames", "markers", "nu0") if k in done},
        },
    }
