"""Engine messages as napari shows them: the controls named, not the command-line flags.

The engine's one-line errors say what to do in ``paperstrain analyze`` terms (``lower
--base-m``); in napari the same advice names the control the user can change.
"""

from __future__ import annotations

import re

__all__ = ["in_gui_terms"]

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
