"""The measurement's noise floor: the paper's static procedure on frames of a sample at rest.

A sample photographed at rest has zero displacement and strain; whatever the analysis
measures in those frames is its noise. :func:`static_noise` takes the first ``n`` frames
as such frames (the sequence before the machine starts): the RMS over frames 1 to n-1 of
every marker's displacement (um), of the mean strains Sy and Sx, and of the local strain
eyy over the nodes (microstrain). RMS about zero, not about the mean, so that the noise of
frame 0 (the reference of every later frame) is counted too: that is the standard
uncertainty of one frame's reading. The fixed plate gives the same floor without a rest
(:func:`~napari_paperstrain.engine.rig.plate_noise`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from napari_paperstrain.engine._errors import PaperStrainError

if TYPE_CHECKING:  # strain sits below the analysis in the engine's layers
    from napari_paperstrain.engine._analysis import Analysis

__all__ = ["NoiseFloor", "static_noise"]


@dataclass(frozen=True)
class NoiseFloor:
    """The noise of a measurement of something that does not move.

    Attributes
    ----------
    source : str
        ``'static frames'`` or ``'fixed plate'``.
    frames : int
        Frames it rests on (frame 0 included).
    position_um : float
        RMS displacement of a still point (um), both axes.
    strain_y_microstrain, strain_x_microstrain : float
        RMS of the mean strain along and across the tensile direction (static frames),
        or of the plate's apparent strain along and across (fixed plate).
    local_strain_microstrain : float or None
        RMS over nodes and frames of the local eyy (static frames only).
    length_mm : float or None
        The length the plate's strain is measured over (fixed plate only).
    """

    source: str
    frames: int
    position_um: float
    strain_y_microstrain: float
    strain_x_microstrain: float
    local_strain_microstrain: float | None = None
    length_mm: float | None = None

    def to_dict(self) -> dict:
        """As summary.json's ``noise_floor`` entry (NaN as None).

        Returns
        -------
        dict
            Field name to value.
        """
        return {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in asdict(self).items()
        }


def _rms(values: np.ndarray) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def static_noise(analysis: Analysis, n_frames: int) -> NoiseFloor:
    """The noise floor from the first ``n_frames`` frames of a sample at rest.

    Parameters
    ----------
    analysis : Analysis
        Whose first ``n_frames`` frames show the sample before any load.
    n_frames : int
        At least 3 (frame 0 and two frames to compare with it), at most the frames given.

    Returns
    -------
    NoiseFloor

    Raises
    ------
    PaperStrainError
        ``n_frames`` out of range.
    """
    n = int(n_frames)
    if not 3 <= n <= analysis.n_frames:
        raise PaperStrainError(
            f"--static-frames {n_frames}: give 3 to {analysis.n_frames} frames at rest "
            "(frame 0 and the frames after it before the load starts)"
        )
    s = analysis.strain
    rest = slice(1, n)
    still = analysis.valid[:n].all(axis=0)  # markers seen in every frame at rest
    disp = s.displacement_mm[rest][:, still]
    local = s.tensor["eyy"][rest]
    return NoiseFloor(
        source="static frames",
        frames=n,
        position_um=1000.0 * _rms(disp),
        strain_y_microstrain=1e6 * _rms(s.mean_y[rest]),
        strain_x_microstrain=1e6 * _rms(s.mean_x[rest]),
        local_strain_microstrain=1e6 * _rms(local),
    )
