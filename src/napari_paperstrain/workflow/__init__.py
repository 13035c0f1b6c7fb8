"""The one run sequence that the command line, projects and napari share.

Check the rig's inputs, track the sequence with the plates followed, remove the camera's
motion, measure, apply the machine's log (:func:`run_analysis`), and write the results
folder as a whole (:func:`replace_dir`), so that every shell gives the same files by
construction. :class:`LiveFrames` is a folder the camera is still writing into, tracked
by the same run as its frames come (:class:`LiveLog`: the machine's export meanwhile).
"""

from napari_paperstrain.workflow._live import LiveFrames, LiveLog
from napari_paperstrain.workflow._outputs import (
    GAUGE_COLUMNS,
    OUTPUT_FILES,
    OutputOptions,
    gauge_strains,
    write_outputs,
)
from napari_paperstrain.workflow._programme import (
    DIRECTIONS,
    PROGRAMME_COLUMNS,
    PROPERTIES,
    SPECIMEN_COLUMNS,
    SUMMARY_COLUMNS,
    Programme,
    ProgrammeError,
    Property,
    Specimen,
    direction_statistics,
    poisson_name,
    read_programme,
    read_strain_csv,
    specimen_properties,
    statistics,
    write_programme_tables,
)
from napari_paperstrain.workflow._remeasure import tracks_from_results
from napari_paperstrain.workflow._report import (
    DEFAULT_LEVELS,
    REPORT_FILE,
    ResultsData,
    analysis_report,
    heterogeneity,
    level_frames,
    programme_report,
    read_results,
    write_analysis_report,
    write_programme_report,
)
from napari_paperstrain.workflow._results_dir import (
    DONE_FILE,
    MARKER_FILE,
    RESULT_FILES,
    DoneRecord,
    check_replaceable,
    check_target,
    default_mode,
    mark_results_folder,
    one_line,
    read_done,
    replace_dir,
    write_done,
)
from napari_paperstrain.workflow._rig import (
    MachineOptionError,
    RigOptions,
    apply_rig,
    check_rig_inputs,
    plate_tracker,
)
from napari_paperstrain.workflow._rig_results import (
    LOCAL_COLUMNS,
    MACHINE_FILES,
    write_machine_results,
)
from napari_paperstrain.workflow._run import RunResult, drain, iter_run, run_analysis, write_run

__all__ = [
    "DEFAULT_LEVELS",
    "DIRECTIONS",
    "DONE_FILE",
    "GAUGE_COLUMNS",
    "LOCAL_COLUMNS",
    "LOCAL_DRAWN",
    "MACHINE_FILES",
    "MARKER_FILE",
    "OUTPUT_FILES",
    "PROGRAMME_COLUMNS",
    "PROPERTIES",
    "REPORT_FILE",
    "RESULT_FILES",
    "SPECIMEN_COLUMNS",
    "SUMMARY_COLUMNS",
    "DoneRecord",
    "LiveFrames",
    "LiveLog",
    "MachineOptionError",
    "OutputOptions",
    "Programme",
    "ProgrammeError",
    "Property",
    "ResultsData",
    "RigOptions",
    "RunResult",
    "Specimen",
    "analysis_report",
    "apply_rig",
    "check_replaceable",
    "check_rig_inputs",
    "check_target",
    "default_mode",
    "direction_statistics",
    "drain",
    "draw_force",
    "draw_sync",
    "gauge_strains",
    "has_force",
    "has_stress",
    "has_sync",
    "heterogeneity",
    "iter_run",
    "jaw_as_crosshead",
    "level_frames",
    "mark_results_folder",
    "one_line",
    "plate_tracker",
    "poisson_name",
    "programme_report",
    "read_done",
    "read_programme",
    "read_results",
    "read_strain_csv",
    "replace_dir",
    "run_analysis",
    "specimen_properties",
    "statistics",
    "tracks_from_results",
    "write_analysis_report",
    "write_done",
    "write_machine_results",
    "write_outputs",
    "write_plots",
    "write_programme_report",
    "write_programme_tables",
    "write_run",
]

# The plots need matplotlib, which the command line does without unless it draws them:
# their names are imported on first use (PEP 562).
_PLOTS = {
    "LOCAL_DRAWN", "draw_force", "draw_sync", "has_force", "has_stress", "has_sync",
    "jaw_as_crosshead", "write_plots",
}  # fmt: skip


def __getattr__(name: str) -> object:
    if name in _PLOTS:
        from napari_paperstrain.workflow import _rig_plots

        return getattr(_rig_plots, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
