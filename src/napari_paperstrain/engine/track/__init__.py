"""Step 5: every later frame matched to the previous grid, with a memory.

The :class:`Tracker` predicts each frame from the last ones, takes the fast path
(:func:`fast_match`: each node refined from its prediction) and falls back to the full
search (:func:`match_frame`, with whole-grid registration after a jump). Whether a
marker is trusted (:func:`dot_asymmetry`, :func:`outlier_nodes`, :func:`find_break`,
:func:`suspect_dots`) goes into the :class:`TrackReport` as :class:`MarkerFlag` bits.
Each trusted marker is then measured by subset correlation (:class:`CorrelationRefiner`:
its frame-0 subset of dot and paper matched by affine IC-GN, :func:`correlate_subsets`),
by the dot template alone, or by the paper's paraboloid (:func:`refine_paraboloid`), as
``Parameters.refine`` says.
"""

from napari_paperstrain.engine.track._confirm import refine_confirmed
from napari_paperstrain.engine.track._correlation import (
    SubsetResult,
    correlate_sequence,
    correlate_subsets,
)
from napari_paperstrain.engine.track._fast import (
    fast_match,
    few_newly_lost,
    fill_smooth,
    local_texture_similarity,
)
from napari_paperstrain.engine.track._refine import (
    MAX_SHIFT_RADII,
    MIN_ZNCC,
    CorrelationRefiner,
    refine_paraboloid,
)
from napari_paperstrain.engine.track._registration import (
    Registration,
    apply_affine,
    compose_affine,
    fit_affine,
    register_pattern,
    texture_points,
    texture_similarity,
)
from napari_paperstrain.engine.track._report import MarkerFlag, TrackReport
from napari_paperstrain.engine.track._search import FrameMatch, distrusted, match_frame
from napari_paperstrain.engine.track._tracker import Tracker
from napari_paperstrain.engine.track._trust import (
    dot_asymmetry,
    find_break,
    first_break,
    link_excess,
    outlier_nodes,
    suspect_dots,
    suspect_unplaced,
)

__all__ = [
    "MAX_SHIFT_RADII",
    "MIN_ZNCC",
    "CorrelationRefiner",
    "FrameMatch",
    "MarkerFlag",
    "Registration",
    "SubsetResult",
    "TrackReport",
    "Tracker",
    "apply_affine",
    "compose_affine",
    "correlate_sequence",
    "correlate_subsets",
    "distrusted",
    "dot_asymmetry",
    "fast_match",
    "few_newly_lost",
    "fill_smooth",
    "find_break",
    "first_break",
    "fit_affine",
    "link_excess",
    "local_texture_similarity",
    "match_frame",
    "outlier_nodes",
    "refine_confirmed",
    "refine_paraboloid",
    "register_pattern",
    "suspect_dots",
    "suspect_unplaced",
    "texture_points",
    "texture_similarity",
]
