"""The one run sequence: check the rig, track, remove the camera's motion, measure, write.

``paperstrain analyze``, ``run`` and ``batch`` (through
:func:`~napari_paperstrain.project.run_project`) and napari's Track button all call
:func:`iter_run` (or :func:`run_analysis`, which drains it with a progress callback),
so that they give the same results by construction:

1. the rig's inputs are checked before any frame is tracked (:func:`check_rig_inputs`: a
   bad log or frame interval fails in seconds, not after the whole sequence);
2. the sequence is tracked (:func:`~napari_paperstrain.engine.iter_track`), the plates
   followed in the same pass (:func:`plate_tracker`: one decode per frame);
3. the fixed plate's motion, the camera's, is removed from the tracks, which are then
   measured once (:func:`apply_rig`; without a rig, :func:`~napari_paperstrain.engine.measure`);
4. the machine's log is synchronised and its force added (:func:`apply_rig`);
5. the result files are written into a folder replaced as a whole (:func:`write_run`
   inside :func:`~napari_paperstrain.workflow.replace_dir`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from napari_paperstrain.engine import (
    Analysis,
    Parameters,
    Tracks,
    iter_track,
    measure,
)
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import MachineLog, write_results
from napari_paperstrain.engine.rig import RigResult
from napari_paperstrain.engine.strain import NodeChoice
from napari_paperstrain.workflow._outputs import OutputOptions, write_outputs
from napari_paperstrain.workflow._rig import (
    RigOptions,
    apply_rig,
    check_rig_inputs,
    plate_tracker,
)
from napari_paperstrain.workflow._rig_results import write_machine_results

__all__ = ["RunResult", "drain", "iter_run", "run_analysis", "write_run"]

T = TypeVar("T")


@dataclass(frozen=True, eq=False)
class RunResult:
    """What one run gives: the analysis, and the rig's result when a rig applies.

    Attributes
    ----------
    analysis : Analysis
        Measured once, with the camera's motion removed when a fixed plate is given.
    rig : RigResult or None
        The plates, image times, synchronisation and forces; None without a rig.
    """

    analysis: Analysis
    rig: RigResult | None = None


def drain(
    gen: Generator[tuple[int, int], None, T], progress: Callable[[int, int], None] | None = None
) -> T:
    """Run a generator that yields ``(done, total)`` to its end; return its value.

    Parameters
    ----------
    gen : generator
        :func:`iter_run`, :func:`~napari_paperstrain.engine.iter_track` or
        :func:`~napari_paperstrain.engine.iter_analyze`.
    progress : callable, optional
        ``progress(done, total)`` after each step.

    Returns
    -------
    object
        The generator's return value.
    """
    while True:
        try:
            done, total = next(gen)
        except StopIteration as stop:
            return stop.value
        if progress is not None:
            progress(done, total)


def _chain(
    *hooks: Callable[[int, np.ndarray], None] | None,
) -> Callable[[int, np.ndarray], None] | None:
    given = [h for h in hooks if h is not None]
    if not given:
        return None
    if len(given) == 1:
        return given[0]

    def both(i: int, frame: np.ndarray) -> None:
        for hook in given:
            hook(i, frame)

    return both


def iter_run(
    frames: Sequence[np.ndarray],
    corners: np.ndarray,
    params: Parameters = Parameters(),
    *,
    corrections: Corrections | None = None,
    rig: RigOptions | None = None,
    log: MachineLog | None = None,
    paths: Sequence[str | os.PathLike[str]] | None = None,
    on_frame: Callable[[int, np.ndarray], None] | None = None,
    on_tracked: Callable[[Tracks], None] | None = None,
) -> Generator[tuple[int, int], None, RunResult]:
    """The whole run of one sequence, yielding ``(frames_done, n_frames)`` after each frame.

    Parameters
    ----------
    frames : sequence of ndarray (M, N)
        Grey frames; a lazy :class:`~napari_paperstrain.engine.io.FrameSequence` is read
        once, one frame at a time.
    corners : ndarray of shape (4, 2)
        The four ROI corner dots (row, col) in the first frame, in any order.
    params : Parameters
        The analysis parameters; ``None`` fields are estimated from the first frame.
    corrections : Corrections, optional
        The user's corrections of the first-frame grid.
    rig : RigOptions, optional
        The plates and the machine's log; None (or options that do not apply): none.
    log : MachineLog, optional
        ``rig``'s log as :func:`check_rig_inputs` read it (read here when None).
    paths : sequence of path-like, optional
        The frame files, for their capture times (default ``frames.paths`` when the
        frames have them).
    on_frame : callable, optional
        ``on_frame(i, frame)`` for every frame while it is in memory, besides the plates.
    on_tracked : callable, optional
        ``on_tracked(tracks)`` with the tracks so far once each frame is tracked
        (:func:`~napari_paperstrain.engine.iter_track`).

    Returns
    -------
    RunResult
        As the generator's return value (``StopIteration.value``).

    Notes
    -----
    A growing source (:class:`~napari_paperstrain.workflow.LiveFrames`, a folder the camera
    is writing into) is tracked as its frames come; the machine's log, which grows during
    the test as well, is then read once the frames end (``log`` is not used), and the
    caller checks the rig's inputs up front.
    """
    n = len(frames)
    growing = bool(getattr(frames, "growing", False))
    if growing:
        log = None  # the export is still being written: apply_rig reads it at the end
    elif log is None:
        log = check_rig_inputs(rig, n)
    plates = plate_tracker(rig, None if growing else n)
    tracks: Tracks = yield from iter_track(
        frames,
        corners,
        params,
        corrections,
        on_frame=_chain(on_frame, None if plates is None else plates.step),
        on_tracked=on_tracked,
    )
    if rig is None or not rig.applies():
        return RunResult(measure(tracks))
    paths = paths if paths is not None else getattr(frames, "paths", None)
    analysis, result = apply_rig(frames, tracks, rig, paths, plates, log)
    return RunResult(analysis, result)


def run_analysis(
    frames: Sequence[np.ndarray],
    corners: np.ndarray,
    params: Parameters = Parameters(),
    *,
    corrections: Corrections | None = None,
    rig: RigOptions | None = None,
    log: MachineLog | None = None,
    paths: Sequence[str | os.PathLike[str]] | None = None,
    on_frame: Callable[[int, np.ndarray], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """:func:`iter_run` to its end, with ``progress(frames_done, n_frames)`` after each frame.

    Parameters
    ----------
    frames, corners, params, corrections, rig, log, paths, on_frame
        As :func:`iter_run`.
    progress : callable, optional
        Called after each frame.

    Returns
    -------
    RunResult
    """
    gen = iter_run(
        frames, corners, params, corrections=corrections, rig=rig, log=log, paths=paths,
        on_frame=on_frame,
    )  # fmt: skip
    return drain(gen, progress)


def write_run(
    folder: Path,
    run: RunResult,
    names: Sequence[str],
    *,
    local_nodes: Sequence[NodeChoice] | None = None,
    quiet: bool = False,
    command: str = "analyze",
    outputs: OutputOptions | None = None,
) -> list[Path]:
    """Write a run's result files into ``folder``: the analysis's, the rig's, the extras.

    Parameters
    ----------
    folder : Path
        The (temporary) results folder that :func:`~napari_paperstrain.workflow.replace_dir`
        fills.
    run : RunResult
        What :func:`iter_run` gave.
    names : sequence of str
        The frame files' names, one per frame, for the result files.
    local_nodes : sequence of NodeChoice, optional
        The nodes of ``local_strain_force.csv`` (default: the centre node and the most
        strained one).
    quiet : bool
        No summary lines on stdout (problems still go to stderr).
    command : str
        The ``paperstrain`` command named in stderr messages.
    outputs : OutputOptions, optional
        Noise floor, gauges and exports (:mod:`._outputs`); ``bottom_row_dy_mm`` and the
        strain rate are added to ``strain.csv`` in any case.

    Returns
    -------
    list of Path
        Every file written (``strain.csv`` once).
    """
    files = list(write_results(run.analysis, folder, names).values())
    extra = write_machine_results(
        run.rig, folder, quiet=quiet, command=command, local_nodes=local_nodes
    )
    extra += write_outputs(folder, run.analysis, run.rig, names, outputs)
    return list(dict.fromkeys(files + extra))
