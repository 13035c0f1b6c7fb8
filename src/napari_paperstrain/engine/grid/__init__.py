"""Step 4: each node of the theoretical grid takes the nearest dot within half a pitch.

:func:`assign_grid` spans the grid between the four snapped corners
(:func:`order_corners`, :func:`snap_corners`) and gives a :class:`GridAssignment`; the
user's :class:`Corrections` (nodes deleted, nodes placed by hand) are applied to it
(:func:`apply_corrections`).
"""

from napari_paperstrain.engine.grid._assign import (
    GridAssignment,
    assign_grid,
    dot_taken,
    grid_nodes,
    grid_shape,
    nearest_unique,
    order_corners,
    quadratic_design,
    snap_corners,
)
from napari_paperstrain.engine.grid._corrections import Corrections, apply_corrections

__all__ = [
    "Corrections",
    "GridAssignment",
    "apply_corrections",
    "assign_grid",
    "dot_taken",
    "grid_nodes",
    "grid_shape",
    "nearest_unique",
    "order_corners",
    "quadratic_design",
    "snap_corners",
]
