"""Whether the results on screen are still those of the inputs on screen, and if not why.

A run's results are of its :class:`~._state.RunInputs`; once the user changes any of
them the maps, plots and summary show another analysis than the one set up. The strain
base and the fit's strain fraction are measured again from the same tracks
(:func:`napari_paperstrain.engine.measure`); anything else (frames, ROI, corrections,
detection parameters) moves the tracked dots, so it needs tracking again.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from napari_paperstrain.gui._state import RunInputs

__all__ = ["MEASURED", "Staleness", "staleness"]

#: Parameters' fields by the control that shows them (the rest: "camera geometry").
_CONTROL_OF = {
    "res_px_per_mm": "RES",
    "pitch_mm": "Pitch",
    "dot_mm": "Dot size",
    "threshold": "Threshold",
    "base_m": "Base m",
    "min_strain_fraction": "Fit: min |Sy| fraction",
}


#: What :func:`napari_paperstrain.engine.measure` applies to tracks as they are.
MEASURED = ("Base m", "Fit: min |Sy| fraction")


@dataclass(frozen=True)
class Staleness:
    """How results differ from the inputs on screen.

    Attributes
    ----------
    changed : tuple of str
        What changed since the run, as the user knows it ("Base m", "corrections"); empty
        when the results are current.
    remeasure : bool
        Only what the tracks are measured with changed (Base m, the fit's fraction): the
        strains can be recomputed without tracking again.
    """

    changed: tuple[str, ...] = ()
    remeasure: bool = False

    @property
    def current(self) -> bool:
        return not self.changed

    def message(self) -> str:
        """One line for the summary and the canvas ("" when current)."""
        if self.current:
            return ""
        todo = "Recompute strains (no tracking)" if self.remeasure else "Track again"
        return f"Results out of date: {', '.join(self.changed)} changed since the run; {todo}"


def staleness(run: RunInputs | None, now: RunInputs) -> Staleness:
    """Compare the inputs of the results shown (``run``) with those on screen (``now``)."""
    if run is None or run == now:
        return Staleness()
    changed: list[str] = []
    if run.image_id != now.image_id:
        changed.append("frames")
    if run.corners != now.corners:
        changed.append("ROI corners")
    if run.corrections != now.corrections:
        changed.append("corrections")
    params: list[str] = []
    for f in fields(run.params):
        if getattr(run.params, f.name) != getattr(now.params, f.name):
            name = _CONTROL_OF.get(f.name, "camera geometry")
            if name not in params:
                params.append(name)
    changed += params
    return Staleness(tuple(changed), set(changed) <= set(MEASURED))
