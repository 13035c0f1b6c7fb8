"""What a project remembers of the viewer: the frame shown, the node followed, the looks.

Display settings only: they are left out of :meth:`~._project_schema.Project.analysis_key`,
so changing a colormap never makes saved results stale, and ``paperstrain run`` ignores
them. napari's project widget captures and applies them (:mod:`._widgets._view`).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, NonNegativeInt

__all__ = ["LayerLook", "ViewRecord"]

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class LayerLook(BaseModel):
    """How one layer was shown; ``colormap`` and ``contrast_limits`` for images only."""

    model_config = _STRICT
    visible: bool = True
    opacity: Annotated[float, Field(ge=0, le=1)] = 1.0
    colormap: str | None = None
    contrast_limits: tuple[float, float] | None = None


class ViewRecord(BaseModel):
    """The viewer as the project was saved.

    Attributes
    ----------
    current_frame : int
        The frame on screen (0-based).
    local_node : (row, col) or None
        The grid node whose local strains the Machine plots tab followed.
    layers : dict of str to LayerLook
        The plugin's layers (frames, ROI, tracked markers, strain maps) by name.
    """

    model_config = _STRICT
    current_frame: NonNegativeInt = 0
    local_node: tuple[NonNegativeInt, NonNegativeInt] | None = None
    layers: dict[str, LayerLook] = Field(default_factory=dict)
