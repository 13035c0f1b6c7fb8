"""Strains of a results folder again, with another base, without tracking again.

``paperstrain analyze FRAMES --results DIR --base-m M --out NEW`` reads the tracked
positions and validity back from ``DIR/fields.npz``, the dot strengths from
``DIR/markers.csv`` and the tracking report (flags, gaps, re-registrations, break) from
``DIR``; the parameters, ROI corners and grid corrections are those ``DIR/summary.json``
records, with the base ``M``. Only the first frame of ``FRAMES`` is read, to set the grid up
as the run did. The positions are those the run measured: with a fixed plate, in the
first frame's camera (its motion removed), so the strains are as the run's; the plate and
machine columns and files are not carried over (run the rig again for those).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import (
    PaperStrainError,
    Parameters,
    Tracks,
    setup_first_frame,
)
from napari_paperstrain.engine.grid import Corrections
from napari_paperstrain.engine.io import read_tracking

__all__ = ["tracks_from_results"]


def _strength(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    strength = np.full(shape, np.nan)
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        for row in csv.DictReader(f):
            if row["strength"]:
                index = int(row["frame"]), int(row["grid_row"]), int(row["grid_col"])
                strength[index] = float(row["strength"])
    return strength


def tracks_from_results(
    folder: str | os.PathLike[str], frame0: np.ndarray, *, base_m: int | None = None
) -> Tracks:
    """The tracks a results folder holds, ready for :func:`~napari_paperstrain.engine.measure`.

    Parameters
    ----------
    folder : path-like
        A results folder of ``paperstrain analyze`` or ``run``.
    frame0 : ndarray (M, N)
        The sequence's first frame (the grid is set up on it as the run did).
    base_m : int, optional
        The new base (half-base in pitches); default the folder's.

    Returns
    -------
    Tracks
        With the folder's parameters (and ``base_m``).

    Raises
    ------
    PaperStrainError
        A file is missing or damaged, or the frame does not give the folder's grid.
    """
    folder = Path(folder)
    try:
        summary = json.loads((folder / "summary.json").read_text())
        given = dict(summary["parameters_given"])
        if base_m is not None:
            given["base_m"] = int(base_m)
        params = Parameters(**given)
        corners = np.array(summary["roi_corners_px"], dtype=float)
        fixes = summary.get("corrections") or {}
        corrections = Corrections(fixes.get("deleted", ()), fixes.get("forced", ()))
        with np.load(folder / "fields.npz") as fields:
            positions, valid = fields["positions_px"], fields["valid"]
            # The subset correlation's figures, when the folder holds them.
            zncc = fields["zncc"] if "zncc" in fields.files else None
            sigma_px = fields["sigma_px"] if "sigma_px" in fields.files else None
        strength = _strength(folder / "markers.csv", valid.shape)
        report = read_tracking(folder, valid.shape)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise PaperStrainError(
            f"--results {folder}: cannot read its results ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); give a folder written by "
            "paperstrain analyze or run"
        ) from None
    first = setup_first_frame(frame0, corners, params, corrections)
    if positions.shape[1:3] != first.assignment.valid.shape:
        raise PaperStrainError(
            f"--results {folder}: its grid {positions.shape[1:3]} is not the "
            f"{first.assignment.valid.shape} grid the first frame gives; give the frames "
            "that run analysed"
        )
    return Tracks(first, params, positions, valid, strength, corrections, report, zncc, sigma_px)
