"""What "Save project" and "Open project" do in their worker threads: no Qt, no layers.

:func:`write_project` saves the project file (and the results of the analysis on screen);
:func:`read_project` loads it, the analysis of its current results and, with a machine
log, the sync and forces of those results for the machine plots
(:func:`~.._rig_restore.restore_rig`).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine import Parameters
from napari_paperstrain.project import (
    FrameChangedWarning,
    Project,
    ViewRecord,
    load_project,
    load_results,
    new_project,
    restore_rig,
    results_current,
    results_dir,
    rig_record,
    save_project,
    save_results,
    verify_frames,
)
from napari_paperstrain.workflow import one_line

if TYPE_CHECKING:
    from napari_paperstrain.engine import Analysis
    from napari_paperstrain.engine.grid import Corrections
    from napari_paperstrain.engine.rig import RigResult
    from napari_paperstrain.workflow import RigOptions

__all__ = ["read_project", "write_project"]


def write_project(
    path: Path,
    frames: list[Path],
    corners: np.ndarray,
    params: Parameters,
    corrections: Corrections,
    analysis: Analysis | None,
    previous: Project | None,
    plates: RigOptions | None = None,
    rig: RigResult | None = None,
    view: ViewRecord | None = None,
) -> tuple[Project, Path | None]:
    """Save a project (and the results of ``analysis``, if given); runs in a worker thread.

    Parameters
    ----------
    path : Path
        The project file.
    frames : list of Path
        The frame files of the image layer.
    corners : ndarray (4, 2)
    params : Parameters
    corrections : Corrections
    analysis : Analysis or None
        Computed from exactly these inputs; None saves no results.
    previous : Project or None
        The project last opened or saved in this viewer: its frame records are kept when
        it lists the same, unchanged, frames (no re-hashing of a long RAW sequence).
    plates : RigOptions or None
        The plate and machine settings (the machine log is fingerprinted here).
    rig : RigResult or None
        ``plates`` applied to ``analysis``: needed with both.
    view : ViewRecord or None
        The viewer's display settings, kept with the project (not with its results).

    Returns
    -------
    project : Project
        As saved.
    results : Path or None
        The results folder written, or one that is current already.
    """
    record = rig_record(plates, path.parent)
    if (
        previous is not None
        and previous.frame_paths() == frames
        and not verify_frames(previous)  # a frame changed: fingerprint it again
    ):
        project = previous.updated(
            roi_corners=corners, params=params, corrections=corrections, rig=record
        )
    else:
        project = new_project(frames, corners, params, corrections, path, rig=record)
    if view is not None:
        project = project.updated(view=view)
    saved = save_project(project, path)
    if analysis is None:  # e.g. saved again where it was opened: its results still hold
        return saved, results_dir(path) if results_current(path) else None
    try:
        return saved, save_results(saved, analysis, rig=rig)
    except (ValueError, OSError) as exc:
        # The project itself is saved: say so, or the user would think nothing was.
        raise ValueError(f"project {path.name} saved, but not its results: {exc}") from None


def read_project(path: Path) -> tuple[Project, Analysis | None, RigResult | None, list[str]]:
    """Load a project and, if its results folder is current, its analysis; in a worker.

    Returns
    -------
    project : Project
    analysis : Analysis or None
    rig : RigResult or None
        The sync and forces of those results, for the plots (with a machine log only).
    messages : list of str
        One line per changed frame, or why the results (or their sync) were not restored.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FrameChangedWarning)
        project = load_project(path)
    messages = [str(w.message) for w in caught if issubclass(w.category, FrameChangedWarning)]
    try:
        analysis = load_results(project)
    except (ValueError, OSError) as exc:  # a results folder that cannot be read back
        analysis = None
        messages.append(f"results not restored: {one_line(str(exc))}; track again")
    rig = None
    if analysis is not None:
        try:
            rig = restore_rig(project, analysis, results_dir(path))
        except (ValueError, OSError) as exc:  # e.g. the machine log moved away since
            messages.append(f"machine plots not restored: {one_line(str(exc))}")
    return project, analysis, rig, messages
