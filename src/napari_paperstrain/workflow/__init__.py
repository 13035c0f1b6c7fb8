"""The one run sequence that the command line, projects and napari share.

Check the rig's inputs, track the sequence with the plates followed, remove the camera's
motion, measure, apply the machine's log (:func:`run_analysis`), and write the results
folder as a whole (:func:`replace_dir`), so that every shell gives the same files by
construction.
"""

from napari_paperstrain.workflow._results_dir import (
    DONE_FILE,
    MARKER_FILE,
    RESULT_FILES,
    DoneRecord,
    check_replaceable,
    check_target,
    default_mode,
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
    "DONE_FILE",
    "LOCAL_COLUMNS",
    "LOCAL_DRAWN",
    "MACHINE_FILES",
    "MARKER_FILE",
    "RESULT_FILES",
    "DoneRecord",
    "MachineOptionError",
    "RigOptions",
    "RunResult",
    "apply_rig",
    "check_replaceable",
    "check_rig_inputs",
    "check_target",
    "default_mode",
    "drain",
    "draw_force",
    "draw_sync",
    "has_force",
    "has_stress",
    "has_sync",
    "iter_run",
    "jaw_as_crosshead",
    "one_line",
    "plate_tracker",
    "read_done",
    "replace_dir",
    "run_analysis",
    "write_done",
    "write_machine_results",
    "write_plots",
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
