"""The napari plugin: the reader, the sample data and the analysis's state, free of Qt.

The dock widgets, the only Qt code of the package, live in :mod:`._qt`; what they share
(:class:`AnalysisState`), what runs in their worker threads (the preview, saving and
opening projects, the plates) and the reader's lazy frame stack are here.
"""

from napari_paperstrain.gui._frame_cache import (
    EXTRA_FRAMES,
    CacheStats,
    PrefetchCache,
    cache_of,
    showing_blank,
)
from napari_paperstrain.gui._messages import geometry_in_gui_terms, in_gui_terms
from napari_paperstrain.gui._plate_pass import PlatePass
from napari_paperstrain.gui._preview import (
    FrameCache,
    PreviewRequest,
    PreviewResult,
    compute_preview,
)
from napari_paperstrain.gui._project_io import read_project, write_project
from napari_paperstrain.gui._reader import (
    FRAME_PATHS_KEY,
    ShownStack,
    lazy_stack,
    napari_get_reader,
    read_sequence,
)
from napari_paperstrain.gui._sample_data import demo_tensile_test
from napari_paperstrain.gui._state import (
    AXIS_LABELS,
    GRID_LAYER,
    MAXIMA_LAYER,
    RESULT_ROLES,
    ROI_LAYER,
    ROI_SHAPE_LAYER,
    ROLE_KEY,
    TRACKED_LAYER,
    TRACKS_LAYER,
    AnalysisState,
    LayerFrames,
    RunInputs,
    layer_key,
    remove_result_layers,
    roi_layer_kwargs,
    same_layer,
    upsert_layer,
)
from napari_paperstrain.gui._view import apply_view, capture_view

__all__ = [
    "AXIS_LABELS",
    "EXTRA_FRAMES",
    "FRAME_PATHS_KEY",
    "GRID_LAYER",
    "MAXIMA_LAYER",
    "RESULT_ROLES",
    "ROI_LAYER",
    "ROI_SHAPE_LAYER",
    "ROLE_KEY",
    "TRACKED_LAYER",
    "TRACKS_LAYER",
    "AnalysisState",
    "CacheStats",
    "FrameCache",
    "LayerFrames",
    "PlatePass",
    "PrefetchCache",
    "PreviewRequest",
    "PreviewResult",
    "RunInputs",
    "ShownStack",
    "apply_view",
    "cache_of",
    "capture_view",
    "compute_preview",
    "demo_tensile_test",
    "geometry_in_gui_terms",
    "in_gui_terms",
    "layer_key",
    "lazy_stack",
    "napari_get_reader",
    "read_project",
    "read_sequence",
    "remove_result_layers",
    "roi_layer_kwargs",
    "same_layer",
    "showing_blank",
    "upsert_layer",
    "write_project",
]
