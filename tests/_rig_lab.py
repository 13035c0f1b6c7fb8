"""The generated rig test of the project tests: frames between two plates and a machine log.

A test held two frames, then strained 1 %, between two plates, seen by a camera that
drifts and turns (:func:`~napari_paperstrain.engine.synth._plates.rig_sequence`); the
machine's plain-CSV log has a clock running :data:`DT` s ahead of the images.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import napari_paperstrain.engine.synth._plates as sp
from _frames import write_tiffs

DT, INTERVAL, START, SPEED = 1.37, 1.0, 3.0, 0.0125  # s, s, s, mm/s
STIFFNESS = 900.0  # N per mm of crosshead
N_FRAMES = 8


def write_rig_lab(folder: Path) -> tuple[sp.RigSequence, Path]:
    """``folder/frames/IMG_*.tif`` (16-bit) and ``folder/machine.csv`` of the rig test.

    Parameters
    ----------
    folder : Path
        The lab folder to write (made if missing).

    Returns
    -------
    tuple
        The generated sequence and ``folder``.
    """
    t = np.arange(N_FRAMES) * INTERVAL
    seq = sp.rig_sequence(SPEED * np.maximum(t + DT - START, 0.0) / 7.0)  # clamps 7 mm apart
    write_tiffs(seq.frames, folder / "frames", "IMG_{:03d}.tif")
    mt = np.arange(0.0, 12.0, 0.02)
    cross = SPEED * np.maximum(mt - START, 0.0)
    rows = [f"{a:.2f},{STIFFNESS * c:.5f},{c:.6f}" for a, c in zip(mt, cross, strict=True)]
    (folder / "machine.csv").write_text("Time [s],Force [N],Crosshead [mm]\n" + "\n".join(rows))
    return seq, folder
