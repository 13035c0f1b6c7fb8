"""Steps 2 and 3: the ROI, the resolution and dot size, the dot filter, sub-pixel centres.

The four corner dots bound the ROI (:func:`check_corners_inside`, :func:`roi_mask`); the
number of dots along each edge and RES (px/mm) follow from them
(:func:`resolution_from_roi`, :func:`estimate_pitch`, :func:`estimate_dot_diameter`);
the zero-DC sinc filter of eq. 3 (:func:`dot_kernel`) and its local maxima above a
threshold find the dots (:func:`detect_dots`), and :func:`refine_subpixel` gives each
its sub-pixel centre. The reference plates' chessboards are found by
:func:`find_chessboard_corners`.
"""

from napari_paperstrain.engine.detect._chessboard import find_chessboard_corners, refine_corners
from napari_paperstrain.engine.detect._corner_pitch import (
    count_gaps,
    grid_contrast,
    pitch_from_corners,
    resolution_from_roi,
)
from napari_paperstrain.engine.detect._dots import (
    Detections,
    default_threshold,
    detect_dots,
    dot_kernel,
    filter_at,
    filter_dots,
    find_maxima,
)
from napari_paperstrain.engine.detect._resolution import (
    NO_GRID_MESSAGE,
    estimate_dot_diameter,
    estimate_pitch,
    estimate_resolution,
)
from napari_paperstrain.engine.detect._roi import (
    check_corners_inside,
    check_forced_inside,
    corner_outside,
    roi_mask,
)
from napari_paperstrain.engine.detect._subpixel import (
    DotTemplate,
    refine_subpixel,
    template_support,
)

__all__ = [
    "NO_GRID_MESSAGE",
    "Detections",
    "DotTemplate",
    "check_corners_inside",
    "check_forced_inside",
    "corner_outside",
    "count_gaps",
    "default_threshold",
    "detect_dots",
    "dot_kernel",
    "estimate_dot_diameter",
    "estimate_pitch",
    "estimate_resolution",
    "filter_at",
    "filter_dots",
    "find_chessboard_corners",
    "find_maxima",
    "grid_contrast",
    "pitch_from_corners",
    "refine_corners",
    "refine_subpixel",
    "resolution_from_roi",
    "roi_mask",
    "template_support",
]
