"""The ``paperstrain`` command line: one module per group of commands.

``analyze``, ``demo`` and ``verify`` (:mod:`._main`), ``run`` and ``batch`` of saved
projects (:mod:`._project`), ``project new|show|set`` (:mod:`._project_cmd`), a test
programme's specimens and the HTML reports (``programme`` and ``report``,
:mod:`._programme`); the camera-geometry flags (:mod:`._geometry`) and the rig's flags
(:mod:`._rig_flags`) are shared by the commands that take them.
"""

from napari_paperstrain.cli._geometry import (
    add_geometry_arguments,
    calibrated_lens,
    choose_corners,
    report_geometry,
)
from napari_paperstrain.cli._main import build_parser, main
from napari_paperstrain.cli._programme import add_programme_commands, programme_rows
from napari_paperstrain.cli._project import (
    DEFAULT_WORKERS,
    add_project_commands,
    batch_targets,
    run_one,
    run_projects,
)
from napari_paperstrain.cli._rig_flags import add_machine_arguments, local_nodes, rig_options

__all__ = [
    "DEFAULT_WORKERS",
    "add_geometry_arguments",
    "add_machine_arguments",
    "add_programme_commands",
    "add_project_commands",
    "batch_targets",
    "build_parser",
    "calibrated_lens",
    "choose_corners",
    "local_nodes",
    "main",
    "programme_rows",
    "report_geometry",
    "rig_options",
    "run_one",
    "run_projects",
]
