"""The camera's view of the grid: homography, lens distortion, mapping, automatic set-up.

With ``Parameters(geometry="projective")`` the grid's homography (:func:`fit_homography`)
and optionally a lens model (:func:`estimate_distortion`) replace step 6's single scale
(:func:`fit_mapping`, :func:`plane_strains`); :func:`geometry_report` and
:func:`grid_quality` say how far the view departs from a square grid seen head-on;
:func:`find_grid` and :func:`propose_roi` find the printed grid with no corners given.
"""

from napari_paperstrain.engine.geometry._distortion import (
    Distortion,
    assign_projective,
    estimate_distortion,
    quality_report,
)
from napari_paperstrain.engine.geometry._homography import (
    TERMS,
    GridHomography,
    Tilt,
    apply_homography,
    dlt,
    fit_homography,
    nodes_mm,
    predict_nodes,
)
from napari_paperstrain.engine.geometry._lattice import FoundGrid, find_grid, propose_roi
from napari_paperstrain.engine.geometry._mapping import (
    CALIBRATION_PATTERNS,
    PlaneMapping,
    calibration_grid,
    fit_mapping,
    geometry_report,
    grid_coverage,
    grid_quality,
    lens_from_image,
    plane_strains,
)
from napari_paperstrain.engine.geometry._perspective_bias import (
    BiasCorrection,
    correct_perspective_bias,
    ellipse_centres,
    perspective_bias,
)

__all__ = [
    "CALIBRATION_PATTERNS",
    "TERMS",
    "BiasCorrection",
    "Distortion",
    "FoundGrid",
    "GridHomography",
    "PlaneMapping",
    "Tilt",
    "apply_homography",
    "assign_projective",
    "calibration_grid",
    "correct_perspective_bias",
    "dlt",
    "ellipse_centres",
    "estimate_distortion",
    "find_grid",
    "fit_homography",
    "fit_mapping",
    "geometry_report",
    "grid_coverage",
    "grid_quality",
    "lens_from_image",
    "nodes_mm",
    "perspective_bias",
    "plane_strains",
    "predict_nodes",
    "propose_roi",
    "quality_report",
]
