"""The plates result of a project's results folder, read back for napari's machine plots.

A results folder written with a machine log holds each frame's image time and the jaw's
travel (``strain.csv``'s ``time_s`` and ``jaw_mm``, written as ``repr`` floats), and the
project names the log: synchronising them again with :func:`~.engine.rig.with_machine_log`
gives the very shift, forces and tensile values that were written, with no frame read.
The plates' corner tracks and the camera's motion are not read back (no plot needs them),
so the result is for showing only: it is never saved as results again.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import Analysis
from napari_paperstrain.engine.io import read_machine_log
from napari_paperstrain.engine.rig import RigResult, with_machine_log
from napari_paperstrain.project._rig import rig_options
from napari_paperstrain.project._schema import Project

__all__ = ["restore_rig"]


def _columns(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    present = [n for n in names if rows and n in rows[0]]
    return {n: np.array([float(r[n]) if r[n] else np.nan for r in rows]) for n in present}


def restore_rig(
    project: Project, analysis: Analysis, folder: str | os.PathLike[str]
) -> RigResult | None:
    """The sync and forces of a project's current results, as they were computed.

    Parameters
    ----------
    project : Project
        With a file (its machine log is resolved against the project's folder).
    analysis : Analysis
        Read back from ``folder`` (:func:`~.project.load_results`): camera motion removed.
    folder : path-like
        The project's current results folder.

    Returns
    -------
    RigResult or None
        None when the project has no machine log (nothing to plot against force).

    Raises
    ------
    ValueError
        The results have no image times, or the log cannot be read
        (:class:`~.engine.MachineError`) or synchronised again.
    OSError
        A file cannot be read.
    """
    options = rig_options(project)
    if options is None or options.log_path is None:
        return None
    folder = Path(folder)
    cols = _columns(folder / "strain.csv", ("time_s", "jaw_mm"))
    if "time_s" not in cols or len(cols["time_s"]) != analysis.n_frames:
        raise ValueError(f"{folder / 'strain.csv'} has no image time per frame; run it again")
    source = json.loads((folder / "sync.json").read_text()).get("time_source")
    log = read_machine_log(
        options.log_path, columns=options.log_columns, segment=options.log_segment
    )
    rig = RigResult(analysis, jaw_mm=cols.get("jaw_mm"), time_s=cols["time_s"],
                    time_source=source)  # fmt: skip
    return with_machine_log(rig, log, **options.sync_settings())
