"""The measurement engine: from pixels to strain, one module per step of the method.

Read the modules in this order to follow one frame from pixels to Poisson's ratio
(Pełczyński, Szewczyk & Bieńkowska, sections 2.2-2.3):

1. :mod:`.frames`      -- files to a float32 grey image in [0, 1]
2. :mod:`.resolution`  -- grid pitch (px), RES (px/mm) and dot size from the image
3. :mod:`.dots`        -- the eq. 3 dot filter, local maxima, sub-pixel vertices
4. :mod:`.grid`        -- the ROI quadrilateral and the first-frame grid assignment
5. :mod:`.track`       -- matching later frames to the previous frame's grid
6. :mod:`.strain`      -- mm coordinates, displacements, local and mean strains (eqs. 1, 4-8)
7. :mod:`.poisson`     -- Poisson's ratio (eq. 9), its fit, jaw slip, strain profiles
8. :mod:`.pipeline`    -- the steps above chained over a sequence, with progress
9. :mod:`.results`     -- the CSV / JSON / NPZ files of an analysis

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
