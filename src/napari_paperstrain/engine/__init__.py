"""The measurement engine: from pixels to strain, one module per step of the method.

Read the modules in this order to follow one frame from pixels to Poisson's ratio
(Pełczyński, Szewczyk & Bieńkowska, sections 2.2-2.3). The steps are the README's
(its step table); within a step, the modules are listed in the order a frame reaches
them, the entry point first.

1. frames: :mod:`.frames` (:mod:`._decode`, :mod:`._bayer` for camera RAW) -- files to
   a float32 grey image in [0, 1]; :func:`~.frames.prefetch` decodes the next frame in
   a thread
2. resolution: :mod:`.roi` (the corners inside the frame, the ROI mask),
   :mod:`.corner_pitch` (:func:`~.corner_pitch.resolution_from_roi`, the entry point),
   :mod:`.resolution` (the spectral pitch and the dot diameter) -- RES (px/mm) and dot
   size from the first frame's ROI
3. dots: :mod:`.dots` -- the eq. 3 dot filter and local maxima; :mod:`.subpixel` --
   sub-pixel dot centres (Newton on the continuous template correlation, not the
   paper's paraboloid)
4. grid: :mod:`.grid` -- the ROI quadrilateral and the first-frame grid assignment,
   with the user's :mod:`.corrections`
   (:mod:`.geometry`'s ``assign_projective`` instead with ``geometry="projective"``)
5. tracking, every later frame: :mod:`.tracker` (:class:`~.tracker.Tracker`, the entry
   point: prediction, memory, flags), :mod:`.track_fast` (the fast path) with
   :mod:`.track_confirm` (refining the confirmed nodes), :mod:`.track_search` (the full search
   of one frame, the fallback) with :mod:`.registration` (whole-grid re-registration
   after a jump), :mod:`.quality` (asymmetric and inconsistent dots, the break) and
   :mod:`.track_report` (the flags and the report)
6. strain: :mod:`.strain` -- mm coordinates, displacements, local and mean strains
   (eqs. 1, 4-8); :mod:`.camera` instead with ``geometry="projective"``
7. Poisson: :mod:`.poisson` -- Poisson's ratio (eq. 9), its fit, jaw slip, profiles
8. pipeline and files: :mod:`.pipeline` chains steps 2 to 7 over a sequence, with
   progress; :mod:`.results` (with :mod:`._results_tracking`) writes the CSV / JSON /
   NPZ files of an analysis

Coordinates are (row, col) = (y, x) px of the full frame, as float64. Integer
coordinates are pixel centres, as in napari: pixel ``(i, j)`` covers ``i - 0.5`` to
``i + 0.5`` and ``j - 0.5`` to ``j + 0.5``, so a point of an M x N frame (rows x cols)
lies in ``0 <= row <= M - 1`` and ``0 <= col <= N - 1``. The ROI corners, the sub-pixel
centres, the ``y_px``/``x_px`` columns of ``markers.csv`` and the napari layers all use
this convention, which is why they agree without any half-pixel shift.

:mod:`.synth` and :mod:`.verify` generate sequences with known motion and reproduce
the paper's Table 1. The test rig of section 2.5: :mod:`.chessboard` and :mod:`.plates`
(reference plates, camera motion), :mod:`.machine` and :mod:`.sync` (the machine's log,
image times, the time shift), :mod:`.tensile` (ISO 1924-2), chained by :mod:`.rig`;
:mod:`.synth_plates` renders plates; :mod:`.local_strain` follows chosen grid nodes' local
strains against the machine's force.
:mod:`.geometry` and :mod:`.camera` measure the camera's view of the
grid (tilt, lens, automatic ROI) and, with ``Parameters(geometry="projective")``, replace
step 6's single scale by the grid's homography. Nothing here imports Qt, napari or magicgui.
"""
