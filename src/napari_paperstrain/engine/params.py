"""The parameters of an analysis: what the user gives, or what the engine estimates."""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["Parameters"]


@dataclass(frozen=True)
class Parameters:
    """Parameters of the method; ``None`` means "estimate it from the first frame".

    Attributes
    ----------
    res_px_per_mm : float or None
        RES, px/mm (eq. 1). Estimated from the grid when None.
    pitch_mm : float
        Distance between printed dots, mm.
    dot_mm : float or None
        Printed dot diameter, mm (the paper's mask assumes 0.2 mm).
    threshold : float or None
        Threshold on the dot-filtered image; automatic when None.
    base_m : int
        Half-base of the local strains in pitches (base B = 2 m pitches, eq. 7).
    min_strain_fraction : float
        Frames used in the Poisson fit: ``|Sy| >= fraction * max |Sy|``.
    """

    res_px_per_mm: float | None = None
    pitch_mm: float = 1.0
    dot_mm: float | None = None
    threshold: float | None = None
    base_m: int = 2
    min_strain_fraction: float = 0.3

    def __post_init__(self):
        checks = [
            (self.res_px_per_mm is None or self.res_px_per_mm > 0, "res must be > 0 px/mm"),
            (self.pitch_mm > 0, "pitch must be > 0 mm"),
            (
                self.dot_mm is None or 0 < self.dot_mm < self.pitch_mm,
                "dot size must be between 0 and the pitch",
            ),
            (
                int(self.base_m) == self.base_m and self.base_m >= 1,
                "base m must be an integer >= 1",
            ),
            (0 <= self.min_strain_fraction < 1, "min strain fraction must be in [0, 1)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid parameter: {message}")

    def to_dict(self) -> dict:
        return asdict(self)
