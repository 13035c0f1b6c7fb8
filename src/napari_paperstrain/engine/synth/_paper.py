"""Synthetic dot-printed paper: images with exactly known dot centres.

The paper (section 2.4) verifies its tracker on a real image enlarged 50 times, warped
and reduced again. That route adds its own resampling error, which is larger than the
0.002 px we aim for. Here every frame is rendered from the continuous scene instead:

* each printed dot is a disc of the material plane mapped by the frame's affine motion,
  blurred by a Gaussian lens PSF and integrated over the square pixel. Its spectrum is
  known in closed form (the Airy-like ``J1`` of a disc, times the PSF and pixel transfer
  functions), so it is synthesised by an inverse FFT on a small oversampled patch;
* paper texture is a sum of random plane waves moved with the material, fibres are
  chains of small Gaussian blobs moved with the material, both blurred and pixel
  integrated exactly in the same way;
* illumination fall-off is a fixed radial gain of the camera, and sensor noise is added
  last from a seeded generator.

The true centre of every dot in every frame is the affine image of its centre in the
material plane, with no interpolation anywhere, so the error of a tracker on these frames
is the tracker's own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.special import j1

__all__ = [
    "Motion",
    "PaperSpec",
    "SyntheticSequence",
    "demo_sequence",
    "draw_scene",
    "grid_centres",
    "image_centre",
    "make_sequence",
    "motion_series",
    "render_frame",
]


@dataclass(frozen=True)
class PaperSpec:
    """What is printed on the paper and how the camera sees it in frame 0.

    Lengths are in pixels of frame 0 unless named ``_mm``.

    Attributes
    ----------
    shape : (int, int)
        Frame shape (rows, cols).
    res_px_per_mm : float
        Resolution of frame 0, px per mm.
    pitch_mm, dot_mm : float
        Printed grid pitch and dot diameter, mm.
    n_rows, n_cols : int
        Dots of the printed grid, centred in the frame.
    angle_deg : float
        The grid's angle in the image (positive turns its rows counter-clockwise).
    blur_px : float
        Gaussian optical blur (sigma), px.
    paper_level, dot_contrast : float
        Grey level of the paper, and how much darker the dots are.
    texture : float
        Amplitude of the paper's texture (its formation), grey levels.
    n_fibres : int
        Dark fibres lying on the paper.
    fibre_contrast : float
        How much darker the fibres are.
    falloff : float
        Fraction of the light lost at the image's corners (0: even light).
    noise_sigma : float
        Sensor noise (sigma), grey levels.
    seed : int
        Seed of the texture, the fibres and the noise.
    """

    shape: tuple[int, int] = (360, 480)
    res_px_per_mm: float = 24.0
    pitch_mm: float = 1.0
    dot_mm: float = 0.25
    n_rows: int = 12
    n_cols: int = 16
    angle_deg: float = 0.0
    blur_px: float = 0.9
    paper_level: float = 0.82
    dot_contrast: float = 0.55
    texture: float = 0.015
    n_fibres: int = 0
    fibre_contrast: float = 0.25
    falloff: float = 0.0
    noise_sigma: float = 0.0
    seed: int = 0

    @property
    def pitch_px(self) -> float:
        """Grid pitch in px of frame 0."""
        return self.res_px_per_mm * self.pitch_mm

    @property
    def dot_radius_px(self) -> float:
        """Dot radius in px of frame 0."""
        return 0.5 * self.dot_mm * self.res_px_per_mm


@dataclass(frozen=True)
class Motion:
    """Frame motion ``x = matrix @ (X - centre) + centre + offset`` in (row, col) px.

    Attributes
    ----------
    matrix : ndarray of shape (2, 2)
        The linear part (identity: no deformation).
    offset : ndarray of shape (2,)
        The translation, (row, col) px.
    """

    matrix: np.ndarray = field(default_factory=lambda: np.eye(2))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def apply(self, points: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """``points`` (..., 2) (row, col) px moved by this motion about ``centre``.

        Parameters
        ----------
        points : ndarray of shape (..., 2)
            Points (row, col) px of the source.
        centre : ndarray of shape (2,)
            Centre of the motion (:func:`image_centre`).

        Returns
        -------
        ndarray of shape (..., 2)
            The moved points.
        """
        return (points - centre) @ np.asarray(self.matrix).T + centre + np.asarray(self.offset)


@dataclass
class SyntheticSequence:
    """A rendered sequence and its ground truth.

    Attributes
    ----------
    frames : list of ndarray
        Grey frames, float32 in [0, 1].
    corners : ndarray of shape (4, 2)
        The ROI's corner dots in frame 0 (row, col) px, TL, TR, BR, BL.
    true_positions : ndarray of shape (F, R, C, 2)
        True centre (row, col) px of every dot in every frame.
    motions : list of Motion
        The motion of each frame from the source.
    spec : PaperSpec
        The paper and its view.
    true_strain_x, true_strain_y : ndarray of shape (F,)
        Eq. 8 strains of the motions (``matrix - 1`` on the diagonal).
    poisson : float
        The true Poisson's ratio (NaN for motions that are no tensile test).
    """

    frames: list[np.ndarray]
    corners: np.ndarray
    true_positions: np.ndarray
    motions: list[Motion]
    spec: PaperSpec
    true_strain_x: np.ndarray
    true_strain_y: np.ndarray
    poisson: float = float("nan")

    @property
    def res_px_per_mm(self) -> float:
        """Resolution of frame 0 in px per mm (``spec.res_px_per_mm``)."""
        return self.spec.res_px_per_mm

    @property
    def pitch_mm(self) -> float:
        """Grid pitch in mm (``spec.pitch_mm``)."""
        return self.spec.pitch_mm

    @property
    def dot_mm(self) -> float:
        """Dot diameter in mm (``spec.dot_mm``)."""
        return self.spec.dot_mm


def grid_centres(spec: PaperSpec) -> np.ndarray:
    """Dot centres of frame 0, shape (n_rows, n_cols, 2), centred in the image.

    Parameters
    ----------
    spec : PaperSpec
        The paper and its view.

    Returns
    -------
    ndarray of shape (n_rows, n_cols, 2)
        (row, col) px, the grid turned by ``spec.angle_deg``.
    """
    rows = (np.arange(spec.n_rows) - (spec.n_rows - 1) / 2) * spec.pitch_px
    cols = (np.arange(spec.n_cols) - (spec.n_cols - 1) / 2) * spec.pitch_px
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    a = np.deg2rad(spec.angle_deg)
    centre = image_centre(spec)
    # A positive angle turns the grid's rows counter-clockwise as seen on screen.
    y = np.cos(a) * rr - np.sin(a) * cc
    x = np.sin(a) * rr + np.cos(a) * cc
    return np.stack([y + centre[0], x + centre[1]], axis=-1)


def image_centre(spec: PaperSpec) -> np.ndarray:
    """The (row, col) px about which frame motions act, near the image's centre.

    Parameters
    ----------
    spec : PaperSpec
        The paper and its view.

    Returns
    -------
    ndarray of shape (2,)
        (row, col) px, 0.173 and -0.291 px off the image's centre.
    """
    # Slightly off the pixel grid so that no dot sits on a symmetric sub-pixel phase.
    return np.array([(spec.shape[0] - 1) / 2 + 0.173, (spec.shape[1] - 1) / 2 - 0.291])


def _oversampling(blur_px: float) -> int:
    # The rendered field is band-limited by the PSF; oversample until its transfer
    # function is below ~1e-8 at the patch Nyquist frequency, so decimation is exact.
    return int(np.clip(np.ceil(6.0 / (np.pi * max(blur_px, 0.3))), 1, 8))


# ``spectrum(ky, kx, idx)``: the elements ``idx``'s continuous transforms on frequency grids;
# one element's own spectrum ignores ``idx`` (None will do).
_Spectrum = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
_OneSpectrum = Callable[[np.ndarray, np.ndarray, np.ndarray | None], np.ndarray]


def _transfer(ky: np.ndarray, kx: np.ndarray, blur_px: float) -> np.ndarray:
    """PSF times pixel-integration transfer function at angular frequencies (rad/px)."""
    gauss = np.exp(-0.5 * blur_px**2 * (ky**2 + kx**2))
    return gauss * np.sinc(ky / (2 * np.pi)) * np.sinc(kx / (2 * np.pi))


def render_patches(
    image: np.ndarray,
    centres: np.ndarray,
    size: int,
    blur_px: float,
    spectrum: _Spectrum,
    chunk: int = 64,
) -> None:
    """Add, around each centre, the field whose spectrum ``spectrum(ky, kx, idx)`` gives.

    ``spectrum`` returns the continuous Fourier transform (relative to the element's
    centre) for the elements ``idx`` on broadcast frequency grids.
    """
    s = _oversampling(blur_px)
    n = size * s
    k = 2 * np.pi * np.fft.fftfreq(n, d=1.0 / s)
    ky, kx = k[None, :, None], k[None, None, :]
    mtf = _transfer(ky, kx, blur_px)
    m, n_cols = image.shape
    for start in range(0, len(centres), chunk):
        idx = np.arange(start, min(start + chunk, len(centres)))
        c = centres[idx]
        origin = np.round(c).astype(int) - size // 2
        frac = c - origin
        phase = np.exp(-1j * (ky * frac[:, 0, None, None] + kx * frac[:, 1, None, None]))
        spec = spectrum(ky, kx, idx) * mtf * phase
        # Continuous inverse transform sampled every 1/s px; keep the integer pixels.
        patch = (np.fft.ifft2(spec).real * s * s)[:, ::s, ::s]
        for p, (r0, c0) in zip(patch, origin, strict=True):
            r1, c1 = r0 + size, c0 + size
            rr0, cc0 = max(r0, 0), max(c0, 0)
            rr1, cc1 = min(r1, m), min(c1, n_cols)
            if rr0 < rr1 and cc0 < cc1:
                image[rr0:rr1, cc0:cc1] += p[rr0 - r0 : rr1 - r0, cc0 - c0 : cc1 - c0]


def disc_spectrum(radius: float, matrix: np.ndarray, amplitude: float) -> _OneSpectrum:
    """Transform of ``amplitude`` on a disc of the material plane mapped by ``matrix``."""
    det = abs(np.linalg.det(matrix))
    mt = np.asarray(matrix).T

    def spectrum(ky: np.ndarray, kx: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
        # f(A^-1 x) has transform |det A| F(A^T k).
        qy = mt[0, 0] * ky + mt[0, 1] * kx
        qx = mt[1, 0] * ky + mt[1, 1] * kx
        q = np.sqrt(qy**2 + qx**2) * radius
        safe = np.where(q > 1e-12, q, 1.0)
        airy = np.where(q > 1e-12, 2 * j1(safe) / safe, 1.0)
        return amplitude * det * np.pi * radius**2 * airy

    return spectrum


def _blob_spectrum(sigma: float, matrix: np.ndarray, amplitude: float) -> _OneSpectrum:
    """Transform of a Gaussian blob (peak ``amplitude``) of the material plane, mapped."""
    cov = sigma**2 * np.asarray(matrix) @ np.asarray(matrix).T
    norm = amplitude * 2 * np.pi * np.sqrt(np.linalg.det(cov))

    def spectrum(ky: np.ndarray, kx: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
        quad = cov[0, 0] * ky**2 + 2 * cov[0, 1] * ky * kx + cov[1, 1] * kx**2
        return norm * np.exp(-0.5 * quad)

    return spectrum


@dataclass(frozen=True)
class _Scene:
    """The random parts of a paper sample, drawn once per sequence, in material coords."""

    wave_vectors: np.ndarray
    wave_amplitudes: np.ndarray
    wave_phases: np.ndarray
    fibre_points: np.ndarray


def draw_scene(spec: PaperSpec) -> _Scene:
    """The random parts of a paper sample: its texture's waves and its fibres.

    Drawn once per sequence from ``spec.seed``, in material coordinates, so that every
    frame renders the same paper moved with the dots.

    Parameters
    ----------
    spec : PaperSpec
        ``texture`` (no waves when 0), ``n_fibres``, ``pitch_px`` and ``seed``.

    Returns
    -------
    _Scene
        96 plane waves (vectors, amplitudes, phases) of wavelengths 0.15 to 2.5 pitches,
        and the points of ``n_fibres`` gently curved threads 0.3 to 1.5 pitches long.
    """
    rng = np.random.default_rng(spec.seed)
    n_waves = 96 if spec.texture > 0 else 0
    # Paper formation: isotropic, most energy at wavelengths of 0.2 to 2 pitches.
    wavelength = spec.pitch_px * np.exp(rng.uniform(np.log(0.15), np.log(2.5), n_waves))
    theta = rng.uniform(0, np.pi, n_waves)
    kmag = 2 * np.pi / wavelength
    vectors = np.stack([kmag * np.sin(theta), kmag * np.cos(theta)], axis=1)
    amplitudes = spec.texture * rng.normal(size=n_waves) * np.sqrt(2.0 / max(n_waves, 1))
    phases = rng.uniform(0, 2 * np.pi, n_waves)
    points = []
    centre = image_centre(spec)
    half = np.array(spec.shape) / 2
    for _ in range(spec.n_fibres):
        # A fibre: a gently curved dark thread 0.3 to 1.5 pitches long.
        start = centre + rng.uniform(-1, 1, 2) * half * 0.8
        length = rng.uniform(0.3, 1.5) * spec.pitch_px
        heading = rng.uniform(0, 2 * np.pi)
        curvature = rng.normal(scale=1.5 / spec.pitch_px)
        steps = max(int(length / 0.6), 2)
        heads = heading + curvature * np.arange(steps) * 0.6
        path = start + np.cumsum(0.6 * np.stack([np.sin(heads), np.cos(heads)], 1), axis=0)
        points.append(path)
    fibre_points = np.concatenate(points) if points else np.zeros((0, 2))
    return _Scene(vectors, amplitudes, phases, fibre_points)


def render_frame(
    spec: PaperSpec,
    motion: Motion | None = None,
    frame_index: int = 0,
    scene: _Scene | None = None,
) -> np.ndarray:
    """Render one frame of the sample moved by ``motion``.

    Parameters
    ----------
    spec : PaperSpec
        The sample, the print and the camera.
    motion : Motion, optional
        Affine motion of the material from frame 0 (identity by default).
    frame_index : int
        Seeds this frame's sensor noise, so every frame has its own noise.
    scene : optional
        The random texture and fibres; drawn from ``spec.seed`` when omitted.

    Returns
    -------
    image : ndarray of shape spec.shape, float32 in [0, 1]
    """
    motion = motion or Motion()
    scene = scene or draw_scene(spec)
    a = np.asarray(motion.matrix, dtype=float)
    centre = image_centre(spec)
    m, n = spec.shape
    image = np.full((m, n), spec.paper_level, dtype=float)

    if len(scene.wave_vectors):
        # A plane wave of the material cos(q.X + phi) is the plane wave k = A^-T q of the
        # image; blur and pixel integration only scale it by the transfer function.
        k = scene.wave_vectors @ np.linalg.inv(a)
        shift = centre + np.asarray(motion.offset)
        phase0 = scene.wave_phases - k @ shift + scene.wave_vectors @ centre
        gain = scene.wave_amplitudes * _transfer(k[:, 0], k[:, 1], spec.blur_px)
        ey = np.exp(1j * (k[:, 0, None] * np.arange(m)[None, :]))
        ex = np.exp(1j * (k[:, 1, None] * np.arange(n)[None, :] + phase0[:, None]))
        image += ((gain[:, None] * ey).T @ ex).real

    r = spec.dot_radius_px
    dot_size = int(2 * np.ceil(np.abs(a).max() * r + 5 * spec.blur_px + 3))
    centres = motion.apply(grid_centres(spec).reshape(-1, 2), centre)
    render_patches(image, centres, dot_size, spec.blur_px, disc_spectrum(r, a, -spec.dot_contrast))
    if len(scene.fibre_points):
        pts = motion.apply(scene.fibre_points, centre)
        render_patches(image, pts, 16, spec.blur_px, _blob_spectrum(0.7, a, -spec.fibre_contrast))

    if spec.falloff:
        yy, xx = np.mgrid[0:m, 0:n]
        r2 = ((yy - m / 2) ** 2 + (xx - n / 2) ** 2) / ((m / 2) ** 2 + (n / 2) ** 2)
        image *= 1 - spec.falloff * r2
    if spec.noise_sigma:
        rng = np.random.default_rng([spec.seed, frame_index, 7])
        image += rng.normal(scale=spec.noise_sigma, size=image.shape)
    return np.clip(image, 0, 1).astype(np.float32)


def motion_series(
    kind: str, n_frames: int, amount: float, angle_deg: float = 30.0
) -> list[Motion]:
    """Motions growing linearly from identity (frame 0) to ``amount`` (last frame).

    ``kind`` is one of the paper's Table 1 cases: ``"translation"`` (vertical, px),
    ``"translation_angle"`` (px along ``angle_deg`` from the vertical), ``"rotation"``
    (degrees), ``"scaling"`` (fraction, along the columns), ``"shear"`` (tan of the
    shear angle); or ``"tensile"`` (strain along the rows with Poisson's ratio 0.25).

    Parameters
    ----------
    kind : str
        The case, as above.
    n_frames : int
        Frames of the series.
    amount : float
        The last frame's motion, in the case's unit.
    angle_deg : float, optional
        Direction of ``"translation_angle"``.

    Returns
    -------
    list of Motion
        One per frame.

    Raises
    ------
    ValueError
        An unknown ``kind``.
    """
    motions = []
    for f in np.linspace(0.0, 1.0, n_frames):
        v = f * amount
        mat, off = np.eye(2), np.zeros(2)
        if kind == "translation":
            off = np.array([v, 0.0])
        elif kind == "translation_angle":
            a = np.deg2rad(angle_deg)
            off = v * np.array([np.cos(a), np.sin(a)])
        elif kind == "rotation":
            a = np.deg2rad(v)
            mat = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        elif kind == "scaling":
            mat = np.diag([1.0, 1.0 + v])
        elif kind == "shear":
            mat = np.array([[1.0, 0.0], [v, 1.0]])
        elif kind == "tensile":
            mat = np.diag([1.0 + v, 1.0 - 0.25 * v])
        else:
            raise ValueError(f"unknown motion kind {kind!r}")
        motions.append(Motion(mat, off))
    return motions


def make_sequence(
    spec: PaperSpec, motions: list[Motion], poisson: float = float("nan")
) -> SyntheticSequence:
    """Render ``motions`` of ``spec`` into a :class:`SyntheticSequence` with its truth.

    Parameters
    ----------
    spec : PaperSpec
        The paper and its view.
    motions : list of Motion
        One per frame.
    poisson : float, optional
        The Poisson's ratio to record in the truth.

    Returns
    -------
    SyntheticSequence
        Frames, ROI corners, true positions and strains.
    """
    scene = draw_scene(spec)
    centre = image_centre(spec)
    g0 = grid_centres(spec)
    frames = [render_frame(spec, mo, i, scene) for i, mo in enumerate(motions)]
    truth = np.stack([mo.apply(g0.reshape(-1, 2), centre).reshape(g0.shape) for mo in motions])
    corners = np.array([g0[0, 0], g0[0, -1], g0[-1, -1], g0[-1, 0]])
    # Engineering strain along the image axes, as eq. 8 measures it on an affine motion.
    strain_y = np.array([mo.matrix[0, 0] - 1.0 for mo in motions])
    strain_x = np.array([mo.matrix[1, 1] - 1.0 for mo in motions])
    return SyntheticSequence(frames, corners, truth, motions, spec, strain_x, strain_y, poisson)


def demo_sequence(
    n_frames: int = 21, max_strain: float = 0.04, seed: int = 1
) -> SyntheticSequence:
    """The built-in tensile test: strain 0 to 4 % along the rows, Poisson's ratio 0.25.

    A textured paper with a few dark fibres, lens blur, fall-off and mild sensor noise,
    photographed with the tensile direction vertical in the image (y = rows).

    Parameters
    ----------
    n_frames : int
        Number of frames; frame 0 is unstrained.
    max_strain : float
        Engineering strain along the rows in the last frame, a fraction (0.04 is 4 %).
        It grows linearly over the frames; across the rows the strain is ``-0.25`` of it.
    seed : int
        Seed of the paper texture, the fibres and the sensor noise.

    Returns
    -------
    SyntheticSequence
        ``frames``: ``n_frames`` float32 images of 420 x 360 px (rows x cols) in [0, 1];
        ``corners``: the (row, col) px of the four corner dots of the 15 x 12 grid in
        frame 0; ``true_positions`` (F, 15, 12, 2) px; ``true_strain_y``,
        ``true_strain_x`` per frame; ``poisson`` 0.25. RES 22 px/mm, pitch 1 mm, dots
        0.25 mm. The moving jaw is above the sample: the bottom rows stay nearly still.
    """
    spec = PaperSpec(
        shape=(420, 360),
        res_px_per_mm=22.0,
        dot_mm=0.25,
        n_rows=15,
        n_cols=12,
        texture=0.02,
        n_fibres=14,
        falloff=0.15,
        noise_sigma=0.004,
        seed=seed,
    )
    motions = motion_series("tensile", n_frames, max_strain)
    # The moving jaw is above the sample: the bottom rows stay nearly still.
    motions = [
        replace(mo, offset=np.array([-(mo.matrix[0, 0] - 1) * 0.45 * 15 * spec.pitch_px, 0.0]))
        for mo in motions
    ]
    return make_sequence(spec, motions, poisson=0.25)
