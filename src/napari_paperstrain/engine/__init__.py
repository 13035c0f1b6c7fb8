"""The measurement engine: from pixels to strain, one subpackage per step of the method.

Open the subpackages in this order to follow one frame from pixels to Poisson's ratio
(Pełczyński, Szewczyk & Bieńkowska, sections 2.2-2.3); each ``__init__`` lists its
public names.

1. :mod:`.io` -- image and camera RAW files to a float32 grey image in [0, 1]; the
   testing machine's log; the result files of an analysis.
2. :mod:`.detect` -- the ROI of four corner dots, the resolution RES (px/mm) and dot
   size, the eq. 3 dot filter, local maxima and sub-pixel dot centres.
3. :mod:`.grid` -- each node of the theoretical grid takes its nearest dot; the user's
   corrections (nodes deleted or placed by hand).
4. :mod:`.track` -- every later frame matched to the previous grid: the tracker, its
   fast and full paths, whole-grid registration, and whether a marker is trusted.
5. :mod:`.geometry` -- the camera's view of the grid: homography, lens distortion, the
   pixel-to-mm mapping, the automatic ROI (used with ``geometry="projective"``).
6. :mod:`.strain` -- mm coordinates, displacements, local and mean strains (eqs. 1,
   4-8), Poisson's ratio (eq. 9) and its fit, jaw slip, profiles, local curves.
7. :mod:`.rig` -- the test rig of section 2.5: chessboard plates, camera motion,
   image times and their synchronisation with the machine's log, tensile properties.

:mod:`.synth` renders sequences with known motion and reproduces the paper's Table 1;
it is apart from the method and nothing in steps 1-7 imports it.

The names here are what a user calls: :func:`analyze` runs steps 2-6 over a sequence
(:func:`iter_analyze` does the same as a generator that yields progress), made of
:func:`setup_first_frame` (frame 0), :func:`iter_track` (each later frame, with the
:class:`~.track.Tracker`, giving :class:`Tracks`) and :func:`measure` (tracks to an
:class:`Analysis`).

Coordinates are (row, col) = (y, x) px of the full frame, as float64. Integer
coordinates are pixel centres, as in napari: pixel ``(i, j)`` covers ``i - 0.5`` to
``i + 0.5`` and ``j - 0.5`` to ``j + 0.5``, so a point of an M x N frame (rows x cols)
lies in ``0 <= row <= M - 1`` and ``0 <= col <= N - 1``. The ROI corners, the sub-pixel
centres, the ``y_px``/``x_px`` columns of ``markers.csv`` and the napari layers all use
this convention, which is why they agree without any half-pixel shift.

Nothing here imports Qt, napari or magicgui.
"""

from napari_paperstrain.engine._errors import (
    CornerError,
    FileError,
    FrameError,
    LocalStrainError,
    MachineError,
    PaperStrainError,
    PlateError,
    RigError,
    SyncError,
    TensileError,
)
from napari_paperstrain.engine._params import (
    DOT_MM,
    GEOMETRIES,
    PITCH_MM,
    REFINES,
    RES_PX_PER_MM,
    DotGeometry,
    Parameters,
)

from napari_paperstrain.engine._analysis import Analysis, FirstFrame, Tracks  # isort: skip
from napari_paperstrain.engine._pipeline import (  # isort: skip
    analyze,
    iter_analyze,
    iter_track,
    measure,
    setup_first_frame,
)

__all__ = [
    "DOT_MM",
    "GEOMETRIES",
    "PITCH_MM",
    "REFINES",
    "RES_PX_PER_MM",
    "Analysis",
    "CornerError",
    "DotGeometry",
    "FileError",
    "FirstFrame",
    "FrameError",
    "LocalStrainError",
    "MachineError",
    "PaperStrainError",
    "Parameters",
    "PlateError",
    "RigError",
    "SyncError",
    "TensileError",
    "Tracks",
    "analyze",
    "iter_analyze",
    "iter_track",
    "measure",
    "setup_first_frame",
]
