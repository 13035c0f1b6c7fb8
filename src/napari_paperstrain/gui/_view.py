"""The viewer's display settings to a project's :class:`~.._project_view.ViewRecord` and back.

Saved with the project: the frame on screen, the node the Machine plots tab follows, and
how the plugin's layers look (visibility, opacity, an image's colormap and contrast). A
layer is matched by name when the project is opened; a look that no longer applies (a
colormap napari does not know, a layer not there) is skipped, never an error.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

from napari.layers import Image

from napari_paperstrain.gui._state import ROLE_KEY, same_layer
from napari_paperstrain.project import LayerLook, ViewRecord

if TYPE_CHECKING:
    import napari
    from napari.layers import Layer

__all__ = ["apply_view", "capture_view"]


def _ours(layer: Layer, frames: Layer | None) -> bool:
    return same_layer(layer, frames) or ROLE_KEY in layer.metadata


def capture_view(
    viewer: napari.viewer.Viewer, frames: Layer | None, local_node: tuple[int, int] | None
) -> ViewRecord:
    """The display settings of ``viewer`` worth keeping with a project."""
    looks = {}
    for layer in viewer.layers:
        if not _ours(layer, frames):
            continue
        extra = {}
        if isinstance(layer, Image):
            extra["colormap"] = layer.colormap.name
            extra["contrast_limits"] = tuple(float(v) for v in layer.contrast_limits)
        looks[layer.name] = LayerLook(
            visible=bool(layer.visible), opacity=float(layer.opacity), **extra
        )
    frame = int(viewer.dims.current_step[0]) if frames is not None and frames.ndim == 3 else 0
    return ViewRecord(current_frame=frame, local_node=local_node, layers=looks)


def apply_view(viewer: napari.viewer.Viewer, view: ViewRecord | None) -> None:
    """Show the saved frame and layer looks (the local node is the caller's to apply)."""
    if view is None:
        return
    for name, look in view.layers.items():
        if name not in viewer.layers:
            continue
        layer = viewer.layers[name]
        layer.visible, layer.opacity = look.visible, look.opacity
        if isinstance(layer, Image):
            with contextlib.suppress(KeyError, ValueError):  # a colormap napari lacks
                if look.colormap is not None:
                    layer.colormap = look.colormap
            if (
                look.contrast_limits is not None
                and look.contrast_limits[0] < look.contrast_limits[1]
            ):
                layer.contrast_limits = list(look.contrast_limits)
    if viewer.dims.ndim >= 3:
        top = int(viewer.dims.nsteps[0]) - 1
        viewer.dims.set_current_step(0, min(view.current_frame, max(top, 0)))
