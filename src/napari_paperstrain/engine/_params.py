"""The parameters of an analysis: what the user gives, or what the engine estimates."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from math import isfinite
from numbers import Real

__all__ = [
    "DOT_MM",
    "GEOMETRIES",
    "PITCH_MM",
    "REFINES",
    "RES_PX_PER_MM",
    "DotGeometry",
    "Parameters",
]

#: The pixel-to-mm mappings of :attr:`Parameters.geometry`.
GEOMETRIES = ("scale", "projective")
#: How a tracked marker is finally measured (:attr:`Parameters.refine`).
REFINES = ("correlation", "dots", "paraboloid")

# Bounds (inclusive) no paper test can leave, so that a typo or an overflowing value (inf,
# 1e300) is refused here in one line instead of overflowing deep in the image code or
# giving NaN strains. 1e5 px/mm is 10 nm per pixel, 20 times finer than what light can
# resolve (about 0.2 um); 1e-3 px/mm, one pixel per metre, leaves dots of even a 1 m
# pitch less than a pixel apart. A 1 um pitch is 20 times finer than a 1200 dpi printer's
# dot and than a paper fibre, 1 m longer than any tensile specimen. Dots go down to 1/20 of
# the finest pitch, so that the engine's own estimate there (>= 0.08 pitch) passes.
#: (lowest, highest) :attr:`Parameters.res_px_per_mm`, px/mm.
RES_PX_PER_MM = (1e-3, 1e5)
#: (lowest, highest) :attr:`Parameters.pitch_mm`, mm.
PITCH_MM = (1e-3, 1e3)
#: (lowest, highest) :attr:`Parameters.dot_mm`, mm (and below the pitch).
DOT_MM = (0.05 * PITCH_MM[0], 1e3)


def _within(value: object, low: float, high: float) -> bool:
    """Whether ``value`` is a real number (not a bool) in ``[low, high]``; NaN is not."""
    return isinstance(value, Real) and not isinstance(value, bool) and low <= value <= high


def _refuse(field: str, flag: str, value: object, wanted: str, remedy: str) -> ValueError:
    shown = f"{value:g}" if _within(value, -float("inf"), float("inf")) else repr(value)
    # The field for the Python API and the project file, the flag for the command line.
    return ValueError(
        f"invalid parameter: {field} ({flag}) must be {wanted}, not {shown}; {remedy}"
    )


@dataclass(frozen=True)
class Parameters:
    """Parameters of the method; ``None`` means "estimate it from the first frame".

    Attributes
    ----------
    res_px_per_mm : float or None
        Pixels per mm of the sample, px/mm: the paper's RES (eq. 1, the sensor's
        resolution) and its scale S (eq. 4) in one number, the pitch in pixels over the
        pitch in mm. Estimated from the grid when None (one value for x and y); else
        within :data:`RES_PX_PER_MM`.
    pitch_mm : float
        Distance between printed dots, mm, within :data:`PITCH_MM`.
    dot_mm : float or None
        Printed dot diameter, mm (the paper's mask assumes 0.2 mm): at least
        ``DOT_MM[0]`` and below the pitch.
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
        node prediction (:mod:`.geometry`), for a tilted camera.
    lens_distortion : bool
        With ``"projective"``: also fit a radial and tangential lens to the first frame's
        grid and correct the marker coordinates with it. Off by default.
    lens_coefficients : (k1, k2, p1, p2) or None
        With ``"projective"``: a lens calibrated beforehand (:func:`.geometry.lens_from_image`
        on a photograph of a grid filling the view), about the image centre with radii
        over the half-diagonal, used instead of fitting one to the first frame.
    refine : {"correlation", "dots", "paraboloid"}
        How each tracked marker is measured after its dot is found in frames 1 on
        (:mod:`napari_paperstrain.engine.track`): its frame-0 subset of dot and paper
        matched by affine subset correlation (default; the dot's position where the
        match fails), the dot template alone (``"dots"``), or the paper's elliptic
        paraboloid on the dot filter's 3 x 3 maximum (``"paraboloid"``). Frame 0 is
        always measured with the dot template.

    Raises
    ------
    ValueError
        A parameter out of its range, in one line naming the field (and its
        ``paperstrain analyze`` flag).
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
    refine: str = "correlation"

    def __post_init__(self) -> None:
        if self.lens_coefficients is not None:
            # A list (from JSON or a caller) would make the frozen parameters unhashable.
            object.__setattr__(self, "lens_coefficients", tuple(self.lens_coefficients))
        self._check_scales()
        checks = [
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
                self.refine in REFINES,
                f"refine {self.refine!r} is not one of {', '.join(REFINES)}",
            ),
            (
                self.lens_coefficients is None or not self.lens_distortion,
                "give either a calibrated lens or lens distortion fitting, not both",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid parameter: {message}")

    def _check_scales(self) -> None:
        """Refuse a resolution, pitch or dot size that is not a number within the bounds."""
        res, pitch, dot = self.res_px_per_mm, self.pitch_mm, self.dot_mm
        if res is not None and not _within(res, *RES_PX_PER_MM):
            raise _refuse(
                "res_px_per_mm",
                "--res",
                res,
                "a number from {:g} to {:g} px/mm".format(*RES_PX_PER_MM),
                "give the photographs' px/mm, or leave it out to estimate it from the grid",
            )
        if not _within(pitch, *PITCH_MM):
            raise _refuse(
                "pitch_mm",
                "--pitch-mm",
                pitch,
                "a number from {:g} to {:g} mm".format(*PITCH_MM),
                "give the printed grid's dot pitch in mm",
            )
        if dot is not None and not (_within(dot, *DOT_MM) and dot < pitch):
            raise _refuse(
                "dot_mm",
                "--dot-mm",
                dot,
                f"a number from {DOT_MM[0]:g} mm to below the pitch ({pitch:g} mm)",
                "give the printed dot diameter in mm, or leave it out to estimate it",
            )

    def to_dict(self) -> dict:
        """Every parameter by field name (:func:`dataclasses.asdict`).

        Returns
        -------
        dict
            Field name to value, ``None`` for those left to estimate; what
            ``summary.json`` holds as ``parameters_given``.
        """
        return asdict(self)


@dataclass(frozen=True)
class DotGeometry:
    """The printed grid as one frame's search sees it: scale, pitch, dot size, threshold.

    One value instead of four floats, so that no call can pass them in another order.

    Attributes
    ----------
    res_px_per_mm : float
        RES, px per mm of the sample.
    pitch_mm : float
        Distance between printed dots, mm.
    dot_mm : float
        Printed dot diameter, mm.
    threshold : float
        Threshold on the dot-filtered image; NaN or inf for the automatic one.
    """

    res_px_per_mm: float
    pitch_mm: float
    dot_mm: float
    threshold: float

    @property
    def pitch_px(self) -> float:
        """The pitch in pixels."""
        return self.res_px_per_mm * self.pitch_mm

    @property
    def radius_px(self) -> float:
        """The dot radius in pixels."""
        return 0.5 * self.dot_mm * self.res_px_per_mm
