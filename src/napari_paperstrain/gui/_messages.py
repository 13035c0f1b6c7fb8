"""Engine messages as napari shows them: the controls named, not the command-line flags.

The engine's one-line errors say what to do in ``paperstrain analyze`` terms (``lower
--base-m``); in napari the same advice names the control the user can change.
"""

from __future__ import annotations

import re

__all__ = ["geometry_in_gui_terms", "in_gui_terms"]

#: The command-line flags the engine's messages name, as the controls napari shows.
_CONTROLS = {
    "--res": "RES (px/mm)",
    "--pitch-mm": "Pitch (mm)",
    "--dot-mm": "Dot size (mm)",
    "--threshold": "Threshold",
    "--base-m": "Base m (pitches)",
    "--min-strain-fraction": "Fit: min |Sy| fraction",
}


def in_gui_terms(message: str) -> str:
    """An engine message with its command-line flags named as napari's controls.

    ``res_px_per_mm (--res)`` becomes ``"RES (px/mm)"``, ``--res/--dot-mm`` becomes
    ``"RES (px/mm)" / "Dot size (mm)"`` and ``lower --base-m`` ``lower "Base m (pitches)"``.
    """
    message = re.sub(r"\b\w+ \((--[a-z-]+)\)", r"\1", message)  # field (flag): the flag
    return re.sub(
        r"--[a-z]+(?:-[a-z]+)*",
        lambda m: f'"{_CONTROLS[m.group(0)]}"' if m.group(0) in _CONTROLS else m.group(0),
        message,
    ).replace('"/"', '" / "')


#: The engine's geometry advice, in terms of the "Camera geometry" controls: the command
#: line's users call functions, napari's tick a box or pick a geometry.
_GEOMETRY_ADVICE = {
    "correct the lens with estimate_distortion": (
        'tick "Correct lens distortion" (with the grid homography)'
    ),
    "map markers with the grid homography": 'choose "Grid homography" as the Geometry',
}


def geometry_in_gui_terms(warning: str) -> str:
    """A grid-quality warning as the "Camera geometry" box shows it.

    The tilt limit gets its unit (``(limit 5)`` is ``(limit 5 deg)``) and the advice
    names the control, not the engine function.
    """
    text = re.sub(r"\(limit ([0-9.]+)\)", r"(limit \1 deg)", warning)
    for engine, gui in _GEOMETRY_ADVICE.items():
        text = text.replace(engine, gui)
    return text
