"""Synthetic sequences with known motion, apart from the method.

Dot-printed paper rendered exactly (:class:`PaperSpec`, :func:`make_sequence`,
:func:`demo_sequence`), seen through a tilted camera (:func:`make_camera_sequence`),
with what goes wrong in real tests (:func:`occlusion_sequence`, :func:`jump_sequence`,
:func:`tear_sequence`), with reference plates (:func:`rig_sequence`), as camera RAW
(:func:`write_dng`); and the paper's verification, Table 1 (:func:`table1`). Nothing in
the method imports this package.
"""

from napari_paperstrain.engine.synth._camera import (
    Camera,
    CameraSequence,
    camera_map,
    make_camera_sequence,
    render_camera_frame,
)
from napari_paperstrain.engine.synth._chessboard import ChessboardPhoto, render_chessboard
from napari_paperstrain.engine.synth._events import (
    Occlusion,
    jump_sequence,
    occlusion_sequence,
    skipped_sequence,
    tear_sequence,
)
from napari_paperstrain.engine.synth._paper import (
    Motion,
    PaperSpec,
    SyntheticSequence,
    demo_sequence,
    draw_scene,
    grid_centres,
    image_centre,
    make_sequence,
    motion_series,
    render_frame,
)
from napari_paperstrain.engine.synth._plates import (
    PlateSpec,
    RigSequence,
    motion_matrix,
    plate_corners,
    render_plate,
    rig_sequence,
)
from napari_paperstrain.engine.synth._raw import GAINS, write_dng
from napari_paperstrain.engine.synth._verify import (
    CASES,
    PAPER_TABLE1,
    VerificationRow,
    cramer_rao_displacement,
    format_estimators,
    format_table,
    run_case,
    table1,
    table1_estimators,
    table1_from_image,
)
from napari_paperstrain.engine.synth._warp import expected_positions, warp_image, warp_sequence

__all__ = [
    "CASES",
    "GAINS",
    "PAPER_TABLE1",
    "Camera",
    "CameraSequence",
    "ChessboardPhoto",
    "Motion",
    "Occlusion",
    "PaperSpec",
    "PlateSpec",
    "RigSequence",
    "SyntheticSequence",
    "VerificationRow",
    "camera_map",
    "cramer_rao_displacement",
    "demo_sequence",
    "draw_scene",
    "expected_positions",
    "format_estimators",
    "format_table",
    "grid_centres",
    "image_centre",
    "jump_sequence",
    "make_camera_sequence",
    "make_sequence",
    "motion_matrix",
    "motion_series",
    "occlusion_sequence",
    "plate_corners",
    "render_camera_frame",
    "render_chessboard",
    "render_frame",
    "render_plate",
    "rig_sequence",
    "run_case",
    "skipped_sequence",
    "table1",
    "table1_estimators",
    "table1_from_image",
    "tear_sequence",
    "warp_image",
    "warp_sequence",
    "write_dng",
]
