"""Camera geometry in ``paperstrain analyze``: proposed ROI, ``--geometry``, quality report.

Kept beside :mod:`.cli` so that the command's contract (flags, file names, CSV columns)
stays in one short module. What this adds to ``analyze``:

* ``--roi`` is optional: without it the largest complete grid rectangle of the first
  frame is used (:func:`~.engine.geometry.find_grid`) and summary.json says
  ``"roi_source": "proposed"`` with the proposed corners;
* ``--geometry projective``, ``--lens-distortion`` and ``--lens-from FILE`` (a lens
  calibrated on another photograph, of a chessboard or a dot grid;
  :class:`~.engine.Parameters`);
* summary.json's ``"quality"``, always, whichever geometry was used
  (:func:`~.engine.geometry.geometry_report`), its warnings printed on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from napari_paperstrain.engine import GEOMETRIES, Analysis, FrameError
from napari_paperstrain.engine.geometry import (
    TERMS,
    calibration_grid,
    estimate_distortion,
    find_grid,
    fit_homography,
    geometry_report,
    grid_coverage,
)
from napari_paperstrain.engine.io import atomic_write, read_frame

__all__ = ["add_geometry_arguments", "calibrated_lens", "choose_corners", "report_geometry"]


def add_geometry_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--geometry`` and ``--lens-distortion`` flags of ``analyze``."""
    parser.add_argument(
        "--geometry",
        choices=GEOMETRIES,
        default="scale",
        help="pixels to mm: one scale (the paper's eq. 4, camera along the sample normal) "
        "or the homography of the first frame's grid, for a tilted camera (scale)",
    )
    parser.add_argument(
        "--lens-distortion",
        action="store_true",
        help="with --geometry projective: fit the lens to the first frame's grid and "
        "correct the marker coordinates with it",
    )
    parser.add_argument(
        "--lens-from",
        default=None,
        metavar="FILE",
        help="with --geometry projective: take the lens from this photograph of a chessboard "
        "or a dot grid (recognised) filling the view (same camera, focus and zoom) instead "
        "of fitting the first frame",
    )


# Below this fraction of the view the lens of one photograph is extrapolated to the image
# corners: on the 613 x 513 px lab chessboards (2 % of the view) the lens of one photo
# makes another photo's grid fit 10 times worse; on OpenCV's 640 x 480 px 9 x 6 boards
# (15 %) it takes the other photos from 0.7-1.2 px to 0.2-0.4 px.
MIN_COVERAGE = 0.1


def calibrated_lens(
    path: str | None,
    pitch_mm: float,
    frame_shape: tuple[int, int] | None = None,
    stream: TextIO | None = None,
) -> tuple[float, ...] | None:
    """``--lens-from``: the lens (k1, k2, p1, p2) calibrated on a photograph, or None.

    The photograph holds a chessboard or a dot grid, recognised
    (:func:`~.engine.geometry.calibration_grid`). What was found and fitted is printed on
    stdout; a target covering less than ``MIN_COVERAGE`` of the view gives a warning on
    ``stream`` (stderr). With ``frame_shape`` (the frames' (M, N)), a photograph of
    another size is refused: the lens is defined about the image centre with radii over
    the half-diagonal, so its coefficients hold only for images of the same size.
    """
    if path is None:
        return None
    try:
        image = read_frame(path)
        if frame_shape is not None and tuple(image.shape[:2]) != tuple(frame_shape[:2]):
            raise ValueError(
                f"the photograph is {image.shape[0]} x {image.shape[1]} px and the frames "
                f"{frame_shape[0]} x {frame_shape[1]}: calibrate on a photograph taken "
                "with the camera at the frames' size, focus and zoom"
            )
        grid, kind = calibration_grid(image)
        lens = estimate_distortion(grid, pitch_mm, image.shape)
    except ValueError as exc:
        raise ValueError(f"--lens-from {path}: {exc}") from None
    target = "inner corners" if kind == "chessboard" else "dots"
    k = ", ".join(f"{name} {v:+.5f}" for name, v in zip(TERMS, lens.coefficients, strict=True))
    raw = fit_homography(grid, pitch_mm, image.shape).residual_px
    print(
        f"lens calibrated on {Path(path).name} ({kind}, {grid.shape[0]} x {grid.shape[1]} "
        f"{target}): {k} (grid fit residual {lens.residual_px:.3f} px, {raw:.3f} without "
        f"the lens; {lens.max_shift_px(image.shape):.1f} px at the image corner)"
    )
    coverage = grid_coverage(grid, image.shape)
    if coverage < MIN_COVERAGE:
        print(
            f"paperstrain analyze: warning: the calibration {kind} covers {coverage:.0%} of "
            f"the view of {Path(path).name}: the lens is extrapolated beyond it and may "
            "make the mapping worse; photograph a target that fills the view",
            file=stream or sys.stderr,
        )
    return tuple(float(v) for v in lens.coefficients)


#: The smallest grid proposed as the ROI: the default strain base (m = 2) needs more
#: than 4 rows and columns of dots.
MIN_PROPOSED_DOTS = 5


def choose_corners(
    corners: np.ndarray | None, frames: Sequence[np.ndarray]
) -> tuple[np.ndarray, dict]:
    """The ROI corners to use, and how they were chosen, for summary.json.

    Parameters
    ----------
    corners : ndarray (4, 2) or None
        The ``--roi`` corners (row, col); None to propose them from the first frame.
    frames : sequence of ndarray
        The sequence (only its first frame is read).

    Returns
    -------
    corners : ndarray (4, 2)
    record : dict
        ``roi_source`` ("given" or "proposed"), and for a proposed ROI its corners
        ``roi_proposed_px`` (TL, TR, BR, BL) and ``roi_proposed_grid`` (rows, cols).
    """
    if corners is not None:
        return np.asarray(corners, float), {"roi_source": "given"}
    try:
        found = find_grid(np.asarray(frames[0]))
    except FrameError:
        raise  # frame 0 cannot be read: --roi would not help
    except ValueError as exc:
        raise ValueError(
            f"no --roi given and the grid could not be found automatically ({exc}); give "
            "--roi Y0,X0,Y1,X1,Y2,X2,Y3,X3"
        ) from None
    rows, cols = found.positions.shape[:2]
    if min(rows, cols) < MIN_PROPOSED_DOTS:
        # Also what a few paper fibres or noise in a lattice-like pattern can give.
        raise ValueError(
            f"no --roi given and the grid found automatically is only {rows} x {cols} dots, "
            f"too few to measure strain on (at least {MIN_PROPOSED_DOTS} x "
            f"{MIN_PROPOSED_DOTS}); give --roi Y0,X0,Y1,X1,Y2,X2,Y3,X3"
        )
    record = {
        "roi_source": "proposed",
        "roi_proposed_px": found.corners.tolist(),
        "roi_proposed_grid": [int(n) for n in found.positions.shape[:2]],
    }
    return found.corners, record


def _json_ready(value):
    """NaN and infinity as null (strict JSON), recursively."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def report_geometry(
    analysis: Analysis, out_dir: str | Path, roi_record: dict, stream: TextIO | None = None
) -> dict:
    """Add the ROI record and the quality report to summary.json; print the report.

    The report's one-line summary goes to stdout, each warning to ``stream`` (stderr).

    Returns
    -------
    dict
        The quality report (:func:`~.engine.geometry.geometry_report`).
    """
    report = _json_ready(geometry_report(analysis))
    path = Path(out_dir) / "summary.json"
    data = json.loads(path.read_text())
    data.update(roi_record)
    data["quality"] = report
    atomic_write(path, json.dumps(data, indent=2).encode())
    if roi_record.get("roi_source") == "proposed":
        rows, cols = roi_record["roi_proposed_grid"]
        corners = "; ".join(f"{y:.1f},{x:.1f}" for y, x in roi_record["roi_proposed_px"])
        print(f"ROI proposed from the grid ({rows} x {cols} dots): corners {corners}")
    tilt, change = report["tilt_deg"]["total"], report["strain_change"]
    line = (
        f"geometry {report['geometry']}: grid fit residual {report['residual_px']:.3f} px, "
        f"tilt {tilt:.1f} deg, lens shift {report['distortion_px']:.2f} px at the corner; "
        f"the homography changes mean strains by up to "
        f"{change['projective_vs_scale'] * 1e6:.0f} microstrain"
    )
    if "lens" in change:
        line += f", the lens correction by {change['lens'] * 1e6:.0f}"
    print(line)
    stream = stream or sys.stderr
    for warning in report["warnings"]:
        print(f"paperstrain analyze: warning: {warning}", file=stream)
    return report
