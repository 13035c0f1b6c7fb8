"""The static procedure's noise floor on markers with a known scatter."""

from __future__ import annotations

import numpy as np
import pytest

from _uniform import uniform_analysis
from napari_paperstrain.engine import PaperStrainError
from napari_paperstrain.engine.strain import static_noise

RES = 18.0  # px/mm of the generated grid


def test_static_noise_is_the_scatter_of_markers_at_rest():
    # Frames 1..5 scatter every marker by 0.05 px per axis about frame 0's place.
    a = uniform_analysis(np.zeros(6), noise_px=0.05)
    floor = static_noise(a, 6)
    assert floor.frames == 6 and floor.source == "static frames"
    assert floor.position_um == pytest.approx(1000 * 0.05 / RES, rel=0.1)  # 2.8 um
    # A mean strain over ~40 bases of 4 mm: far below one base's sqrt(2) 2.8 um / 4 mm.
    one_base = 1e6 * np.sqrt(2) * 0.05 / RES / 4.0
    assert 0 < floor.strain_y_microstrain < one_base / 2
    assert floor.local_strain_microstrain == pytest.approx(one_base, rel=0.35)
    quiet = static_noise(uniform_analysis(np.zeros(6)), 6)
    assert quiet.position_um < 1e-6 and quiet.strain_y_microstrain < 1e-3


def test_static_frames_out_of_range_are_refused():
    a = uniform_analysis(np.zeros(4))
    for n in (2, 5):
        with pytest.raises(PaperStrainError, match="--static-frames"):
            static_noise(a, n)
