"""napari sample data: the engine's synthetic tensile test, with its ROI corners."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from napari_paperstrain.engine.synth import demo_sequence
from napari_paperstrain.gui._state import ROI_LAYER, axis_labels, roi_layer_kwargs

__all__ = ["demo_tensile_test"]


@lru_cache(maxsize=1)
def _demo():
    # Rendering takes seconds; the frames are never modified (each call stacks a copy).
    return demo_sequence()


def demo_tensile_test() -> list[tuple[Any, dict, str]]:
    """The demo sequence (21 frames, 0 to 4 % strain, nu = 0.25) and its 4 ROI corners.

    Returns
    -------
    list of layer data tuples
        An (F, M, N) image stack and the "ROI corners" points (row, col) on frame 0.
    """
    seq = _demo()
    stack = np.stack(seq.frames)
    image = (
        stack,
        {
            "name": "Demo tensile test",
            "contrast_limits": [0.0, 1.0],
            "axis_labels": axis_labels(3),
            "metadata": {
                "paperstrain_demo": {
                    "res_px_per_mm": seq.res_px_per_mm,
                    "pitch_mm": seq.pitch_mm,
                    "dot_mm": seq.dot_mm,
                    "poisson": seq.poisson,
                }
            },
        },
        "image",
    )
    corners = (np.asarray(seq.corners, float), {"name": ROI_LAYER, **roi_layer_kwargs()}, "points")
    return [image, corners]
