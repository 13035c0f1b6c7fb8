"""Projects: an annotated analysis saved in one JSON file, opened again, rerun headless.

:func:`new_project`, :func:`save_project` and :func:`load_project` read and write the
schema (:class:`Project`); :func:`run_project` reruns one through the workflow and
writes its results folder; :func:`results_current` says whether that folder is still
the project's; :func:`edit_project` changes a saved one in place (atomically, checked
first) and :func:`project_summary` describes one (:func:`results_status`: current, stale
or never run, and why).
"""

from napari_paperstrain.project._edit import (
    CONTROL_DECIMALS,
    PARAMETER_FIELDS,
    EditReport,
    edit_project,
    estimate_parameters,
    parameter_value,
    set_parameters,
)
from napari_paperstrain.project._files import verify_frames
from napari_paperstrain.project._rig import rig_options, rig_record
from napari_paperstrain.project._rig_restore import restore_rig
from napari_paperstrain.project._schema import (
    SCHEMA_VERSION,
    CorrectionsRecord,
    FrameChangedWarning,
    FrameRecord,
    LogColumns,
    Project,
    ProjectError,
    RigRecord,
    file_sha256,
    format_project,
    parse_project,
    stored_path,
)
from napari_paperstrain.project._store import (
    load_project,
    load_results,
    new_project,
    results_current,
    results_dir,
    run_project,
    save_project,
    save_results,
)
from napari_paperstrain.project._summary import (
    CURRENT,
    NEVER_RUN,
    STALE,
    project_summary,
    results_status,
)
from napari_paperstrain.project._view import LayerLook, ViewRecord

__all__ = [
    "CONTROL_DECIMALS",
    "CURRENT",
    "NEVER_RUN",
    "PARAMETER_FIELDS",
    "SCHEMA_VERSION",
    "STALE",
    "CorrectionsRecord",
    "EditReport",
    "FrameChangedWarning",
    "FrameRecord",
    "LayerLook",
    "LogColumns",
    "Project",
    "ProjectError",
    "RigRecord",
    "ViewRecord",
    "edit_project",
    "estimate_parameters",
    "file_sha256",
    "format_project",
    "load_project",
    "load_results",
    "new_project",
    "parameter_value",
    "parse_project",
    "project_summary",
    "restore_rig",
    "results_current",
    "results_dir",
    "results_status",
    "rig_options",
    "rig_record",
    "run_project",
    "save_project",
    "save_results",
    "set_parameters",
    "stored_path",
    "verify_frames",
]
