"""A dot-grid paper sequence rendered from the physics, independently of the engine.

Nothing here imports ``napari_paperstrain``: the scene is modelled from what a camera
sees of a laser-printed 1 mm dot grid on paper under tension, so that the engine and
its rivals are scored on images their authors did not make.

The model, in the order light meets it:

* paper, in material coordinates (the undeformed sheet, px of frame 0): a reflectance
  of cloudy formation (a band-limited random field of flocs, ``formation_mm`` across)
  and fine fibres (many faint thin segments), both relative to white;
* toner dots: one per grid node, placed with printer jitter (``jitter`` of the pitch,
  std), each an irregular, not centrally symmetric outline (radius with random
  harmonics 1 to 5), a soft edge (toner is ragged at ~10 um) and internal mottle;
* dark fibres lying on top of the print (some across dots), thin segments that are
  part of the material and stretch with it;
* the deformation: an affine map about the image centre (shift, rotation, stretch
  along the rows with Poisson contraction along the columns, shear), ramped linearly
  over the frames; every layer above is evaluated at ``A^-1 (x - t)``;
* illumination fall-off in camera coordinates (a radial vignette);
* optics: a Gaussian point-spread function applied to the supersampled radiance, then
  each pixel integrates its ``supersample x supersample`` sub-samples (box);
* sensor: Poisson photon noise of ``full_well`` electrons at white and Gaussian read
  noise (``read_noise``, of white), i.e. signal-dependent noise.

Truth: each dot's ink-weighted centroid in material coordinates (its printed centre),
mapped by the frame's affine map. The first frame is undeformed.

A supersample spacing of 1/4 px and an ink edge and fibre profile of >= 0.35 px keep
the sampled scene band-limited well within the supersampling (aliasing below 1e-6 of
the contrast), so the rendering itself adds no position error worth the name.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage as ndi
from scipy.special import erfc

__all__ = [
    "Deformation",
    "PaperScene",
    "RenderedSequence",
    "crb_displacement",
    "render",
    "sensor_noise",
    "with_noise",
]


@dataclass(frozen=True)
class Deformation:
    """An affine deformation of the sheet about the image centre, at its full amount.

    ``stretch`` is the strain along the rows (the tensile axis), ``poisson`` the ratio
    of the contraction along the columns, ``shear`` the engineering shear strain
    (symmetric), ``rotation_deg`` a rigid rotation and ``shift`` (row, col) px.
    """

    shift: tuple[float, float] = (0.0, 0.0)
    rotation_deg: float = 0.0
    stretch: float = 0.0
    poisson: float = 0.3
    shear: float = 0.0

    def matrix(self, t: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(A, offset) at fraction ``t`` of the deformation: ``x = A (X - c) + c + offset``."""
        eps_r = t * self.stretch
        eps_c = -self.poisson * eps_r
        g = 0.5 * t * self.shear
        strain = np.array([[1 + eps_r, g], [g, 1 + eps_c]])
        a = np.deg2rad(t * self.rotation_deg)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return rot @ strain, t * np.asarray(self.shift, float)


@dataclass(frozen=True)
class PaperScene:
    """What is printed, on what paper, seen by which camera (see the module docstring)."""

    res_px_per_mm: float = 60.0
    dot_mm: float = 0.2
    pitch_mm: float = 1.0
    n_rows: int = 8
    n_cols: int = 11
    margin_mm: float = 1.2
    jitter: float = 0.005
    irregularity: float = 0.05
    ink: float = 0.85
    ink_mottle: float = 0.04
    edge_um: float = 8.0
    formation: float = 0.03
    formation_mm: float = 0.4
    fine_fibres: float = 0.025
    dark_fibres: int = 10
    fibre_contrast: float = 0.35
    fibre_nodes: tuple[tuple[int, int], ...] = ()
    falloff: float = 0.15
    blur_px: float = 1.0
    supersample: int = 4
    full_well: float | None = None
    read_noise: float = 0.0
    exposure: float = 0.85
    seed: int = 0

    @property
    def pitch_px(self) -> float:
        """Grid pitch in px."""
        return self.res_px_per_mm * self.pitch_mm

    @property
    def shape(self) -> tuple[int, int]:
        """Image (rows, cols)."""
        span = 2 * self.margin_mm * self.res_px_per_mm
        return (
            int(round((self.n_rows - 1) * self.pitch_px + span)),
            int(round((self.n_cols - 1) * self.pitch_px + span)),
        )

    def noise_variance(self, clean: np.ndarray) -> np.ndarray:
        """Per-pixel noise variance of a clean frame (Poisson-Gaussian)."""
        var = np.full(clean.shape, self.read_noise**2)
        if self.full_well:
            var = var + np.clip(clean, 0, None) / self.full_well
        return var


@dataclass
class RenderedSequence:
    """Frames, their noise-free versions and the truth."""

    scene: PaperScene
    frames: list[np.ndarray]
    clean: list[np.ndarray]
    #: (F, R, C, 2) where each marker's printed centre is, (row, col) px.
    truth: np.ndarray
    #: The four corner markers (row, col) of frame 0 (truth).
    corners: np.ndarray
    #: Per frame (A, offset) of the deformation.
    motions: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)


class _Print:
    """The printed sheet: dots, fibres and paper, as functions of material position."""

    def __init__(self, scene: PaperScene, rng: np.random.Generator) -> None:
        self.s = scene
        p = scene.pitch_px
        rows, cols = scene.shape
        self.origin = np.array([scene.margin_mm, scene.margin_mm]) * scene.res_px_per_mm
        # Dots on every node that can show in a frame (the grid goes on beyond the ROI).
        lo = -np.ceil(self.origin / p) - 2
        hi = np.ceil((np.array([rows, cols]) - self.origin) / p) + 2
        self.i0, self.j0 = int(lo[0]), int(lo[1])
        ni, nj = int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1
        self.nodes_shape = (ni, nj)
        ii, jj = np.mgrid[0:ni, 0:nj]
        nominal = self.origin + p * np.stack([ii + self.i0, jj + self.j0], axis=-1)
        self.centre = nominal + rng.normal(0, scene.jitter * p, (ni, nj, 2))
        r0 = 0.5 * scene.dot_mm * scene.res_px_per_mm
        self.radius = r0 * (1 + rng.normal(0, 0.02, (ni, nj)))
        self.harm_a = scene.irregularity * rng.rayleigh(0.6, (ni, nj, 5)) / np.arange(1, 6) ** 0.5
        self.harm_phi = rng.uniform(0, 2 * np.pi, (ni, nj, 5))
        self.darkness = scene.ink * (1 + rng.normal(0, 0.02, (ni, nj)))
        self.edge = max(0.35, scene.edge_um * 1e-3 * scene.res_px_per_mm)
        self.reach = self.radius * (1 + self.harm_a.sum(-1)) + 6 * self.edge
        self._paper_field(rng)
        self._fibres(rng)

    # -- paper -------------------------------------------------------------------------
    def _paper_field(self, rng: np.random.Generator) -> None:
        """Formation and fine fibres on a material grid of 0.5 px, with a margin."""
        s = self.s
        self.tex_step = 0.5
        pad = 0.1 * max(s.shape) + 10
        self.tex_lo = np.array([-pad, -pad])
        n = (np.array(s.shape) + 2 * pad) / self.tex_step
        shape = tuple(int(v) + 1 for v in n)
        floc = s.formation_mm * s.res_px_per_mm / self.tex_step
        cloud = ndi.gaussian_filter(rng.normal(size=shape), floc / 2.5, mode="wrap")
        cloud *= s.formation / max(cloud.std(), 1e-12)
        fine = np.zeros(shape)
        # Fine fibres: ~15 um wide, 0.3 to 1.5 mm long, of random direction.
        n_fib = int(shape[0] * shape[1] * self.tex_step**2 / (0.05 * s.pitch_px) ** 2)
        n_fib = min(n_fib, 40000)
        length = rng.uniform(0.3, 1.5, n_fib) * s.res_px_per_mm / self.tex_step
        ang = rng.uniform(0, np.pi, n_fib)
        start = rng.uniform(0, 1, (n_fib, 2)) * np.array(shape)
        for t in np.linspace(0, 1, 24):
            pts = start + t * length[:, None] * np.stack([np.sin(ang), np.cos(ang)], axis=-1)
            r = np.clip(pts[:, 0].astype(int), 0, shape[0] - 1)
            c = np.clip(pts[:, 1].astype(int), 0, shape[1] - 1)
            np.add.at(fine, (r, c), rng.choice([-1.0, 1.0], n_fib))
        width = max(1.0, 0.015 * s.res_px_per_mm / self.tex_step)
        fine = ndi.gaussian_filter(fine, width / 2.355 + 0.7, mode="wrap")
        fine *= s.fine_fibres / max(fine.std(), 1e-12)
        self.tex_coef = ndi.spline_filter(cloud + fine, order=3, mode="mirror")

    def paper(self, X: np.ndarray) -> np.ndarray:
        """Relative paper reflectance at material points X (..., 2)."""
        q = (X - self.tex_lo) / self.tex_step
        v = ndi.map_coordinates(
            self.tex_coef, [q[..., 0], q[..., 1]], order=3, prefilter=False, mode="mirror"
        )
        return 1.0 + v

    # -- dark fibres -------------------------------------------------------------------
    def _fibres(self, rng: np.random.Generator) -> None:
        """Dark fibres (segments): random ones and one across each of ``fibre_nodes``."""
        s = self.s
        rows, cols = s.shape
        segs = []
        width = max(0.4, 0.012 * s.res_px_per_mm)  # ~12 um std of the profile
        for _ in range(s.dark_fibres):
            a = rng.uniform(0, np.pi)
            length = rng.uniform(0.8, 3.0) * s.pitch_px
            mid = rng.uniform([0, 0], [rows, cols])
            d = 0.5 * length * np.array([np.sin(a), np.cos(a)])
            segs.append((mid - d, mid + d, width, s.fibre_contrast * rng.uniform(0.5, 1)))
        r0 = 0.5 * s.dot_mm * s.res_px_per_mm
        for i, j in s.fibre_nodes:
            c = self.marker_centre_nominal(i, j)
            a = rng.uniform(0, np.pi)
            length = 1.2 * s.pitch_px
            d = 0.5 * length * np.array([np.sin(a), np.cos(a)])
            # Off the dot's centre by a third of its radius: it breaks the dot's symmetry.
            n = np.array([np.cos(a), -np.sin(a)]) * r0 / 3
            segs.append((c + n - d, c + n + d, width, s.fibre_contrast))
        self.segs = segs

    def marker_centre_nominal(self, i: int, j: int) -> np.ndarray:
        """Nominal material position of marker (i, j) of the ROI grid."""
        return self.origin + self.s.pitch_px * np.array([i, j], float)

    def fibres(self, X: np.ndarray) -> np.ndarray:
        """Transmittance of the dark fibres at material points X (H, W, 2), a near-affine grid.

        Each fibre is evaluated only on the rows and columns of ``X`` whose material
        points can come within 5 profile widths of it.
        """
        out = np.ones(X.shape[:-1])
        row_lo, row_hi = X[:, :, 0].min(axis=1), X[:, :, 0].max(axis=1)
        col_lo, col_hi = X[:, :, 1].min(axis=0), X[:, :, 1].max(axis=0)
        for a, b, w, c in self.segs:
            lo = np.minimum(a, b) - 5 * w
            hi = np.maximum(a, b) + 5 * w
            rs = np.flatnonzero((row_hi >= lo[0]) & (row_lo <= hi[0]))
            cs = np.flatnonzero((col_hi >= lo[1]) & (col_lo <= hi[1]))
            if not len(rs) or not len(cs):
                continue
            sl = (slice(rs[0], rs[-1] + 1), slice(cs[0], cs[-1] + 1))
            P = X[sl]
            ab = b - a
            t = np.clip(((P - a) @ ab) / (ab @ ab), 0, 1)
            d2 = np.sum((P - a - t[..., None] * ab) ** 2, axis=-1)
            out[sl] *= 1 - c * np.exp(-0.5 * d2 / w**2)
        return out

    # -- dots --------------------------------------------------------------------------
    def coverage(
        self, X: np.ndarray, node: tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """Ink coverage in [0, 1] at X (..., 2) from the nearest node's dot (or ``node``)."""
        p = self.s.pitch_px
        if node is None:
            k = np.rint((X - self.origin) / p).astype(int)
            ii = np.clip(k[..., 0] - self.i0, 0, self.nodes_shape[0] - 1)
            jj = np.clip(k[..., 1] - self.j0, 0, self.nodes_shape[1] - 1)
        else:
            ii, jj = node
        flat = ii * self.nodes_shape[1] + jj
        cen = self.centre.reshape(-1, 2)
        d0 = X[..., 0] - cen[flat, 0]
        d1 = X[..., 1] - cen[flat, 1]
        rho2 = d0 * d0 + d1 * d1
        out = np.zeros(rho2.shape)
        # Only where the dot can reach (the rest of the sheet is paper).
        near = rho2 < self.reach.ravel()[flat] ** 2
        ii, jj = ii[near], jj[near]
        d = np.stack([d0[near], d1[near]], axis=-1)
        rho = np.sqrt(rho2[near])
        th = np.arctan2(d[..., 0], d[..., 1])
        rad = np.ones_like(rho)
        for m in range(5):
            rad += self.harm_a[ii, jj, m] * np.cos((m + 1) * th - self.harm_phi[ii, jj, m])
        rad *= self.radius[ii, jj]
        out[near] = 0.5 * erfc((rho - rad) / (np.sqrt(2) * self.edge)) * self.darkness[ii, jj]
        return out

    def reflectance(self, X: np.ndarray) -> np.ndarray:
        """Reflectance of the sheet at material points X (..., 2)."""
        paper = self.paper(X)
        mottle = 1 + self.s.ink_mottle * (paper - 1) / max(self.s.formation, 1e-9)
        ink = np.clip(self.coverage(X) * mottle, 0, 1)
        return paper * (1 - ink) * self.fibres(X)

    def dot_centroid(self, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
        """Ink-weighted centroid (material) of dots (ii, jj): their printed centres."""
        n = 96
        r_max = self.radius[ii, jj] * (1 + self.harm_a[ii, jj].sum(-1)) + 5 * self.edge
        u = np.linspace(-1, 1, n)
        gy, gx = np.meshgrid(u, u, indexing="ij")
        grid = np.stack([gy, gx], -1)[None] * r_max[:, None, None, None]
        X = self.centre[ii, jj][:, None, None, :] + grid
        node = (
            np.broadcast_to(ii[:, None, None], X.shape[:-1]),
            np.broadcast_to(jj[:, None, None], X.shape[:-1]),
        )
        w = self.coverage(X, node)
        return np.einsum("kab,kabc->kc", w, X) / w.sum(axis=(1, 2))[:, None]


def _render_frame(pr: _Print, A: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Noise-free frame: supersampled radiance, optics blur, pixel integration."""
    s = pr.s
    rows, cols = s.shape
    ss = s.supersample
    centre = 0.5 * (np.array([rows, cols], float) - 1)
    Ainv = np.linalg.inv(A)
    sub = (np.arange(ss) + 0.5) / ss - 0.5  # sub-sample offsets within a pixel
    pad = int(np.ceil(4 * s.blur_px)) + 1  # px of border so the blur sees beyond the frame
    ry = (np.arange(-pad, rows + pad)[:, None] + sub[None]).ravel()
    rx = (np.arange(-pad, cols + pad)[:, None] + sub[None]).ravel()
    radiance = np.empty((len(ry), len(rx)), np.float32)
    diag = np.hypot(*centre)
    for start in range(0, len(ry), 256):  # strips keep the temporaries small
        yy, xx = np.meshgrid(ry[start : start + 256], rx, indexing="ij")
        x = np.stack([yy, xx], -1)
        X = (x - centre - off) @ Ainv.T + centre
        light = 1 - s.falloff * ((yy - centre[0]) ** 2 + (xx - centre[1]) ** 2) / diag**2
        radiance[start : start + 256] = pr.reflectance(X) * light
    if s.blur_px > 0:
        radiance = ndi.gaussian_filter(radiance, s.blur_px * ss, mode="nearest", truncate=5)
    binned = radiance.reshape(rows + 2 * pad, ss, cols + 2 * pad, ss).mean(axis=(1, 3))
    return s.exposure * binned[pad:-pad, pad:-pad].astype(float)


def render(scene: PaperScene, deformation: Deformation, n_frames: int = 11) -> RenderedSequence:
    """Render ``n_frames`` frames from undeformed to ``deformation``, with the truth.

    Parameters
    ----------
    scene : PaperScene
        The print, paper, camera and sensor.
    deformation : Deformation
        Its full amount is reached at the last frame, linearly from none at frame 0.
    n_frames : int
        Frames in the sequence.

    Returns
    -------
    RenderedSequence
    """
    rng = np.random.default_rng(scene.seed)
    pr = _Print(scene, rng)
    rows, cols = scene.shape
    centre = 0.5 * (np.array([rows, cols], float) - 1)
    ii, jj = np.mgrid[0 : scene.n_rows, 0 : scene.n_cols]
    node_i = (ii - pr.i0).ravel()
    node_j = (jj - pr.j0).ravel()
    X = pr.dot_centroid(node_i, node_j)
    clean, truth, motions = [], [], []
    for k in range(n_frames):
        t = k / max(n_frames - 1, 1)
        A, off = deformation.matrix(t)
        clean.append(_render_frame(pr, A, off))
        truth.append(((X - centre) @ A.T + centre + off).reshape(scene.n_rows, scene.n_cols, 2))
        motions.append((A, off))
    frames = sensor_noise(scene, clean, scene.seed + 1000)
    truth = np.stack(truth)
    corners = truth[0][[0, 0, -1, -1], [0, -1, -1, 0]]
    return RenderedSequence(scene, frames, clean, truth, corners, motions)


def sensor_noise(scene: PaperScene, clean: list[np.ndarray], seed: int) -> list[np.ndarray]:
    """Noisy versions of ``clean`` frames: Poisson photons and Gaussian read noise.

    A new ``seed`` gives a new realisation of the same scene, for statistics of the
    noise without rendering again.
    """
    rng = np.random.default_rng(seed)
    out = []
    for img in clean:
        noisy = img
        if scene.full_well:
            noisy = rng.poisson(np.clip(img, 0, None) * scene.full_well) / scene.full_well
        if scene.read_noise:
            noisy = noisy + rng.normal(0, scene.read_noise, img.shape)
        out.append(np.asarray(noisy, float))
    return out


def crb_displacement(seq: RenderedSequence, half: float, frame: int) -> np.ndarray:
    """Cramér-Rao bound (std, px) of each marker's displacement from frame 0 to ``frame``.

    The Fisher information of a shift from one frame is ``sum grad I grad I^T / var``
    over the pixels within ``half`` (a square) of the marker, with the noise-free
    frame's gradients (of its interpolating cubic spline) and the Poisson-Gaussian
    variance; the displacement's bound adds frame 0's and the frame's variances (both
    are noisy). Returns (R, C, 2).
    """
    out = 0.0
    for f in (0, frame):
        img = seq.clean[f]
        coef = ndi.spline_filter(img, order=3, mode="mirror")
        gr = 0.5 * (np.roll(coef, -1, 0) - np.roll(coef, 1, 0))
        gc = 0.5 * (np.roll(coef, -1, 1) - np.roll(coef, 1, 1))
        var = seq.scene.noise_variance(img)
        pos = seq.truth[f].reshape(-1, 2)
        crb = np.empty_like(pos)
        h = int(np.floor(half))
        for k, (r, c) in enumerate(pos):
            rr, cc = int(round(r)), int(round(c))
            sl = (slice(rr - h, rr + h + 1), slice(cc - h, cc + h + 1))
            w = 1 / var[sl]
            info = np.array(
                [
                    [np.sum(w * gr[sl] ** 2), np.sum(w * gr[sl] * gc[sl])],
                    [np.sum(w * gr[sl] * gc[sl]), np.sum(w * gc[sl] ** 2)],
                ]
            )
            crb[k] = np.diag(np.linalg.inv(info))
        out = out + crb
    return np.sqrt(out).reshape(seq.truth.shape[1:])


def with_noise(scene: PaperScene, full_well: float = 10000.0, read: float = 0.002) -> PaperScene:
    """``scene`` with Poisson-Gaussian sensor noise (defaults: a small-pixel sensor)."""
    return replace(scene, full_well=full_well, read_noise=read)
