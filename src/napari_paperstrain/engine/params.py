"""The parameters of an analysis: what the user gives, or what the engine estimates."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from math import isfinite

__all__ = ["GEOMETRIES", "Parameters"]

#: The pixel-to-mm mappings of :attr:`Parameters.geometry`.
GEOMETRIES = ("scale", "projective")


@dataclass(frozen=True)
class Parameters:
    """Parameters of the method; ``None`` means "estimate it from the first frame".

    Attributes
    ----------
    res_px_per_mm : float or None
        Pixels per mm of the sample, px/mm: the paper's RES (eq. 1, the sensor's
        resolution) and its scale S (eq. 4) in one number, the pitch in pixels over the
        pitch in mm. Estimated from the grid when None (one value for x and y).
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
    geometry : {"scale", "projective"}
        How marker pixels become mm: ``"scale"`` is the paper's single RES (eq. 4, the
        camera looking along the sample normal); ``"projective"`` maps every frame with
        the homography of the first frame's grid and assigns that grid with projective
        node prediction (:mod:`.camera`), for a tilted camera.
    lens_distortion : bool
        With ``"projective"``: also fit a radial and tangential lens to the first frame's
        grid and correct the marker coordinates with it. Off by default.
    lens_coefficients : (k1, k2, p1, p2) or None
        With ``"projective"``: a lens calibrated beforehand (:func:`.camera.lens_from_image`
        on a photograph of a grid filling the view), about the image centre with radii
        over the half-diagonal, used instead of fitting one to the first frame.
    """

    res_px_per_mm: float | None = None
    pitch_mm: float = 1.0
    dot_mm: float | None = None
    threshold: float | None = None
    base_m: int = 2
    min_strain_fraction: float = 0.3
    geometry: str = "scale"
    lens_distortion: bool = False
    lens_coefficients: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.lens_coefficients is not None:
            # A list (from JSON or a caller) would make the frozen parameters unhashable.
            object.__setattr__(self, "lens_coefficients", tuple(self.lens_coefficients))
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
            (
                self.geometry in GEOMETRIES,
                f"geometry {self.geometry!r} is not one of {', '.join(GEOMETRIES)}",
            ),
            (
                not self.lens_distortion or self.geometry == "projective",
                "lens distortion correction needs geometry 'projective' (--geometry projective)",
            ),
            (
                self.lens_coefficients is None
                or (
                    len(self.lens_coefficients) == 4 and all(map(isfinite, self.lens_coefficients))
                ),
                "lens coefficients must be 4 finite numbers k1, k2, p1, p2",
            ),
            (
                self.lens_coefficients is None or self.geometry == "projective",
                "a calibrated lens needs geometry 'projective' (--geometry projective)",
            ),
            (
                self.lens_coefficients is None or not self.lens_distortion,
                "give either a calibrated lens or lens distortion fitting, not both",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid parameter: {message}")

    def to_dict(self) -> dict:
        """Every parameter by field name (:func:`dataclasses.asdict`)."""
        return asdict(self)
