"""The lens models tried on the webcam photos of issue 6, and the residuals they leave.

Run ``python scripts/lens_models.py`` (needs the webcam photos in
``../shared/data/dot_grids/circles_7x7_webcam``; about half a minute). The issue asks for
a residual below 0.3 px after the homography on those photos; photo 13 (21.8 deg tilt)
keeps 0.5 px with the engine's lens (k1, k2, p1, p2 about the image centre). This prints,
for each photo, the RMS and the largest residual (px, in the observed image) of the grid
fit under

* (a) lens models fitted to the photo alone: k3, a free distortion centre, the division
  model, with each parameter's standard error (from the Jacobian at the solution and the
  residual variance) so that a model degenerate with the homography shows as one;
* (b) one lens of the webcam fitted to several photos at once (shared lens, one homography
  per photo), and the lens of photos 1 and 5 carried over to photo 13;
* (c) other centre estimators: sub-pixel edge points on rays and an ellipse fit
  (:class:`skimage.measure.EllipseModel`), on the image and on the lens-corrected edge
  points (a distorted circle is not an ellipse), on a flat-fielded image (glare), and
  OpenCV's own centres (the ``.dat`` files);
* (d) not a camera model, a diagnostic: the same fits with the sheet bent into a cylinder
  (height ``b X^2`` along the grid's rows, seen by the pinhole of the homography's
  decomposition), with the photo's own lens and with the lens of photos 1 and 5.

It is a record of an investigation, not engine code: every lens here maps normalised
image offsets ``n`` (over the half-diagonal, about the image centre plus the free centre)
to distorted ones. Brown-Conrady ``n (1 + k1 r^2 + k2 r^4 + k3 r^6)`` plus the tangential
terms as in OpenCV; the division model has undistorted ``u = d / (1 + l1 r_d^2 + l2 r_d^4)``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi
from scipy.optimize import least_squares
from skimage.measure import EllipseModel
from skimage.morphology import disk

from napari_paperstrain.engine import Parameters, setup_first_frame
from napari_paperstrain.engine.geometry import (
    apply_homography,
    dlt,
    estimate_distortion,
    find_grid,
    nodes_mm,
)
from napari_paperstrain.engine.io import read_frame

ROOT = Path(__file__).resolve().parents[1]
WEBCAM = ROOT.parent / "shared" / "data" / "dot_grids" / "circles_7x7_webcam"
PHOTOS = (1, 5, 13)
NAMES = ("k1", "k2", "k3", "p1", "p2", "cy", "cx")
ENGINE = ("k1", "k2", "p1", "p2")  # the engine's lens (engine/geometry.py)


def webcam_grid(index: int) -> tuple[np.ndarray, np.ndarray]:
    """(image, 7 x 7 grid (row, col) px) of a webcam photo, with no corners given."""
    image = read_frame(WEBCAM / f"circles{index}.png")
    first = setup_first_frame(image, find_grid(image).corners, Parameters(base_m=1))
    return image, first.assignment.positions


def _brown(n: np.ndarray, k: dict) -> np.ndarray:
    y, x = n[..., 0], n[..., 1]
    r2 = x * x + y * y
    radial = 1 + k["k1"] * r2 + k["k2"] * r2**2 + k["k3"] * r2**3
    xd = x * radial + 2 * k["p1"] * x * y + k["p2"] * (r2 + 2 * x * x)
    yd = y * radial + k["p1"] * (r2 + 2 * y * y) + 2 * k["p2"] * x * y
    return np.stack([yd, xd], axis=-1)


def _division(n: np.ndarray, k: dict) -> np.ndarray:
    """Undistorted to distorted offsets: ``d = u (1 + l1 r_d^2 + l2 r_d^4)``, by iteration."""
    d = n.copy()
    for _ in range(100):
        r2 = np.sum(d * d, axis=-1, keepdims=True)
        d, last = n * (1 + k["k1"] * r2 + k["k2"] * r2**2), d
        if np.max(np.abs(d - last)) < 1e-14:
            break
    return d


@dataclass
class Frame:
    """Normalisation of the 640 x 480 photos: image centre and half-diagonal."""

    shape: tuple[int, int] = (480, 640)

    @property
    def centre(self) -> np.ndarray:
        return (np.asarray(self.shape, float) - 1) / 2

    @property
    def scale(self) -> float:
        return float(np.hypot(*self.shape) / 2)


FRAME = Frame()


def _view(lens: dict, model: str, h8: np.ndarray, qn: np.ndarray) -> np.ndarray:
    """Observed px of the normalised plane nodes ``qn`` through homography and lens."""
    c = np.array([lens["cy"], lens["cx"]])
    n = apply_homography(np.append(h8, 1.0).reshape(3, 3), qn) - c
    d = _brown(n, lens) if model == "brown" else _division(n, lens)
    return (d + c) * FRAME.scale + FRAME.centre


def _start(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised plane nodes and the normalised DLT homography (8 numbers) of a grid."""
    q = nodes_mm(grid.shape[:2], 1.0).reshape(-1, 2)
    qc, qs = q.mean(axis=0), np.abs(q - q.mean(axis=0)).max()
    tq = np.array([[1 / qs, 0, -qc[0] / qs], [0, 1 / qs, -qc[1] / qs], [0, 0, 1]])
    c, s = FRAME.centre, FRAME.scale
    tp = np.array([[1 / s, 0, -c[0] / s], [0, 1 / s, -c[1] / s], [0, 0, 1]])
    h = tp @ dlt(q, grid.reshape(-1, 2)) @ np.linalg.inv(tq)
    return apply_homography(tq, q), (h / h[2, 2]).ravel()[:8]


@dataclass
class LensFit:
    """A lens shared by several photos, one homography each; residuals in observed px."""

    lens: dict
    sd: dict
    corr: np.ndarray
    rms: list[float]
    max: list[float]


def fit_lens(grids: list[np.ndarray], free: tuple[str, ...], model: str = "brown") -> LensFit:
    """Least squares of the reprojection error (px) over all photos; no trimming.

    The standard errors are ``sqrt(diag(s^2 (J^T J)^-1))`` with ``s^2`` the residual
    variance per coordinate: a parameter that trades with the homography shows a large
    one and a correlation near +-1 with another.
    """
    starts = [_start(g) for g in grids]
    nl = len(free)

    def lens_of(x: np.ndarray) -> dict:
        return dict(dict.fromkeys(NAMES, 0.0), **dict(zip(free, x[:nl], strict=True)))

    def residuals(x: np.ndarray) -> np.ndarray:
        lens = lens_of(x)
        out = [
            _view(lens, model, x[nl + 8 * i : nl + 8 * i + 8], qn) - g.reshape(-1, 2)
            for i, ((qn, _), g) in enumerate(zip(starts, grids, strict=True))
        ]
        return np.concatenate(out).ravel()

    x0 = np.concatenate([np.zeros(nl)] + [h for _, h in starts])
    sol = least_squares(residuals, x0, method="lm", x_scale="jac")
    norms = np.linalg.norm(sol.fun.reshape(len(grids), -1, 2), axis=-1)
    s2 = np.sum(sol.fun**2) / (sol.fun.size - sol.x.size)
    cov = s2 * np.linalg.pinv(sol.jac.T @ sol.jac)[:nl, :nl]
    sd = np.sqrt(np.diag(cov))
    return LensFit(
        lens_of(sol.x),
        dict(zip(free, sd, strict=True)),
        cov / np.outer(sd, sd),
        [float(np.sqrt(np.mean(n**2))) for n in norms],
        [float(n.max()) for n in norms],
    )


def homography_residual(grid: np.ndarray, lens: dict, model: str = "brown") -> tuple:
    """(RMS, max) px of the homography alone fitted to ``grid`` through a fixed lens."""
    qn, h0 = _start(grid)
    p = grid.reshape(-1, 2)
    sol = least_squares(lambda h: (_view(lens, model, h, qn) - p).ravel(), h0, method="lm")
    n = np.linalg.norm(sol.fun.reshape(-1, 2), axis=-1)
    return float(np.sqrt(np.mean(n**2))), float(n.max())


def _edge_points(image: np.ndarray, centre: np.ndarray, reach: float) -> np.ndarray:
    """Sub-pixel points of steepest ascent on 64 rays (parabola through the peak)."""
    angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    step = 0.1
    t = np.arange(0.2 * reach, reach, step)
    rays = np.stack([np.sin(angles), np.cos(angles)], axis=-1)
    pts = centre + t[None, :, None] * rays[:, None, :]
    profile = ndi.map_coordinates(image, pts.reshape(-1, 2).T, order=3, mode="nearest")
    slope = np.gradient(profile.reshape(len(angles), len(t)), step, axis=1)
    out = []
    for k, s in enumerate(slope):
        j = int(np.argmax(s))  # dark dot on bright paper: the edge is where it rises most
        if 0 < j < len(t) - 1:
            a, b, c = s[j - 1 : j + 2]
            out.append(centre + (t[j] + 0.5 * (a - c) / (a - 2 * b + c) * step) * rays[k])
    return np.array(out)


def _ellipse_centre(points: np.ndarray) -> np.ndarray:
    model = EllipseModel.from_estimate(points)
    return np.asarray(model.center, float) if model else np.full(2, np.nan)


def edge_centres(image: np.ndarray, grid: np.ndarray, undistort=None) -> np.ndarray:
    """Dot centres from edge points and an ellipse fit; with ``undistort`` (observed px
    to ideal px) the edge points are corrected before the fit and the centre returned
    as ideal px (a circle through a lens is no ellipse; through a pinhole it is)."""
    img = ndi.gaussian_filter(np.asarray(image, float), 1.0)
    pitch = np.nanmedian(np.linalg.norm(np.diff(grid, axis=1), axis=-1))
    out = np.full(grid.shape, np.nan)
    for idx in np.ndindex(grid.shape[:2]):
        c = grid[idx]
        for _ in range(3):
            c = _ellipse_centre(_edge_points(img, c, 0.4 * pitch))
        if undistort is not None:
            c = _ellipse_centre(undistort(_edge_points(img, c, 0.4 * pitch)))
        out[idx] = c
    return out


def flat_field(image: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The image over its paper level (a grey closing wider than a dot): glare removed."""
    pitch = np.nanmedian(np.linalg.norm(np.diff(grid, axis=1), axis=-1))
    r = int(0.45 * pitch)
    paper = ndi.grey_closing(np.asarray(image, float), footprint=disk(r))
    return image / ndi.gaussian_filter(paper, 0.5 * r)


def opencv_centres(index: int, grid: np.ndarray) -> np.ndarray:
    """OpenCV's centres of a photo (``.dat``), in the order of ``grid``'s nodes."""
    text = (WEBCAM / f"circles_corners{index}.dat").read_text().split("data:")[1]
    xy = np.array([float(v) for v in re.findall(r"[-+]?\d+\.\d+e[-+]\d+", text)])
    ref = xy.reshape(-1, 2)[:, ::-1]
    d = np.linalg.norm(grid.reshape(-1, 1, 2) - ref[None], axis=-1)
    return ref[d.argmin(axis=1)].reshape(grid.shape)


def fit_bent_sheet(grid: np.ndarray, focal_px: float, lens: dict | None = None) -> tuple:
    """(RMS, max, sag) of homography + cylinder bend (+ the engine's lens when None).

    The sheet's height ``b Xn^2`` (``Xn`` the column coordinate over half the grid's
    width) adds ``lam Z K r3`` to the homogeneous image point, ``H = lam K [r1 r2 t]``
    with ``K = diag(f, f, 1)`` about the image centre; ``sag`` is the height at the grid's
    left and right edges over the pitch (its sign depends on the handedness).
    """
    qn, h0 = _start(grid)
    p = grid.reshape(-1, 2)
    f = focal_px / FRAME.scale
    k = np.diag([f, f, 1.0])
    free = () if lens is not None else ENGINE
    nl = len(free)

    def predict(x: np.ndarray) -> np.ndarray:
        h = np.append(x[nl : nl + 8], 1.0).reshape(3, 3)
        m = np.linalg.inv(k) @ h
        r3 = np.cross(m[:, 0], m[:, 1])
        r3 *= np.linalg.norm(m[:, 0]) / np.linalg.norm(r3)  # lam r3, lam = |K^-1 h1|
        pts = np.column_stack([qn, np.ones(len(qn))]) @ h.T
        pts += np.outer(x[-1] * qn[:, 1] ** 2, k @ r3)
        n = pts[:, :2] / pts[:, 2:]
        terms = lens or dict(dict.fromkeys(NAMES, 0.0), **dict(zip(free, x[:nl], strict=True)))
        return _brown(n, terms) * FRAME.scale + FRAME.centre

    x0 = np.concatenate([np.zeros(nl), h0, [0.0]])
    sol = least_squares(lambda x: (predict(x) - p).ravel(), x0, method="lm", x_scale="jac")
    n = np.linalg.norm(sol.fun.reshape(-1, 2), axis=-1)
    half_width = (grid.shape[1] - 1) / 2  # pitches: qn's unit is the half-extent
    return float(np.sqrt(np.mean(n**2))), float(n.max()), float(sol.x[-1] * half_width)


def _undistorter(lens: dict):
    def undistort(p: np.ndarray) -> np.ndarray:
        d = (p - FRAME.centre) / FRAME.scale
        u = d.copy()
        for _ in range(100):
            u = u + (d - _brown(u, lens))
        return u * FRAME.scale + FRAME.centre

    return undistort


def _distorter(lens: dict):
    return lambda u: _brown((u - FRAME.centre) / FRAME.scale, lens) * FRAME.scale + FRAME.centre


def _cells(fits: list[tuple[float, float]]) -> str:
    return "  ".join(f"{r:6.3f} {m:6.3f}" for r, m in fits)


MODELS = (
    ("none", (), "brown"),
    ("k1", ("k1",), "brown"),
    ("k1 k2 p1 p2 (engine)", ENGINE, "brown"),
    ("k1 k2 k3 p1 p2", ("k1", "k2", "k3", "p1", "p2"), "brown"),
    ("k1 k2 + centre", ("k1", "k2", "cy", "cx"), "brown"),
    ("k1 k2 p1 p2 + centre", (*ENGINE, "cy", "cx"), "brown"),
    ("k1 k2 k3 + centre", ("k1", "k2", "k3", "cy", "cx"), "brown"),
    ("k1 k2 k3 p1 p2 + centre", NAMES, "brown"),
    ("division l1", ("k1",), "division"),
    ("division l1 l2", ("k1", "k2"), "division"),
    ("division l1 + centre", ("k1", "cy", "cx"), "division"),
    ("division l1 l2 + centre", ("k1", "k2", "cy", "cx"), "division"),
)


def main() -> None:
    data = {i: webcam_grid(i) for i in PHOTOS}
    grids = [data[i][1] for i in PHOTOS]
    head = "  ".join(f"c{i:<2d} rms    max" for i in PHOTOS)
    print(f"(a) each photo alone; residual px          {head}")
    single = {}
    for name, free, model in MODELS:
        fits = [fit_lens([g], free, model) for g in grids]
        single[name] = fits
        print(f"  {name:40s} {_cells([(f.rms[0], f.max[0]) for f in fits])}")
    print("  parameters (over the half-diagonal; centre offsets too) +- standard error:")
    shown = ("k1 k2 p1 p2 (engine)", "k1 k2 k3 + centre", "k1 k2 k3 p1 p2 + centre")
    for name in (*shown, "division l1 l2 + centre"):
        for i, f in zip(PHOTOS, single[name], strict=True):
            par = " ".join(f"{k} {f.lens[k]:+.3f}({f.sd[k]:.3f})" for k in f.sd)
            print(f"    {name} c{i}: {par}")
    for name in shown[1:]:
        others = [homography_residual(g, single[name][2].lens) for g in grids]
        print(f"  the lens {name} of c13 on each photo: {_cells(others)}")

    print(f"(b) one lens for photos 1, 5 and 13          {head}")
    for name, free, model in MODELS[1:]:
        f = fit_lens(grids, free, model)
        print(f"  {name:40s} {_cells(list(zip(f.rms, f.max, strict=True)))}")
    for name, free, model in MODELS[1:]:
        f = fit_lens(grids[:2], free, model)
        cells = [*zip(f.rms, f.max, strict=True), homography_residual(grids[2], f.lens, model)]
        print(f"  photos 1, 5 only (13 carried over): {name:24s}  {_cells(cells)}")

    print(f"(c) centre estimators; homography, engine lens  {head}")
    found = {"engine (template correlation)": grids}
    found["edge points + ellipse"] = [edge_centres(data[i][0], data[i][1]) for i in PHOTOS]
    found["the same on a flat-fielded image"] = [
        edge_centres(flat_field(*data[i]), data[i][1]) for i in PHOTOS
    ]
    lenses = [f.lens for f in single["k1 k2 p1 p2 (engine)"]]
    found["ellipse of lens-corrected edges"] = [
        _distorter(k)(edge_centres(data[i][0], data[i][1], _undistorter(k)))
        for i, k in zip(PHOTOS, lenses, strict=True)
    ]
    found["OpenCV (.dat)"] = [opencv_centres(i, data[i][1]) for i in PHOTOS]
    for name, centres in found.items():
        shift = [np.linalg.norm(c - g, axis=-1).max() for c, g in zip(centres, grids, strict=True)]
        hom = [fit_lens([c], ()) for c in centres]
        lens = [fit_lens([c], ENGINE) for c in centres]
        joint = fit_lens(centres, ENGINE)
        moves = ", ".join(f"{s:.2f}" for s in shift)
        print(f"  {name} (largest move from the engine's: {moves} px)")
        print(f"    {'homography':38s} {_cells([(f.rms[0], f.max[0]) for f in hom])}")
        print(f"    {'+ its own lens':38s} {_cells([(f.rms[0], f.max[0]) for f in lens])}")
        both = list(zip(joint.rms, joint.max, strict=True))
        print(f"    {'+ one lens for the three':38s} {_cells(both)}")

    print("(d) diagnostic, not a camera model: the sheet bent into a cylinder")
    lens15 = fit_lens(grids[:2], ENGINE).lens
    for i, (image, grid) in data.items():
        focal = estimate_distortion(grid, 1.0, image.shape).homography.tilt_deg().focal_px
        own, carried = fit_bent_sheet(grid, focal), fit_bent_sheet(grid, focal, lens15)
        print(
            f"  c{i} (f {focal:.0f} px): own lens {own[0]:.3f} {own[1]:.3f} (sag "
            f"{own[2]:+.3f} pitch); lens of 1 and 5 {carried[0]:.3f} {carried[1]:.3f} "
            f"(sag {carried[2]:+.3f})"
        )


if __name__ == "__main__":
    main()
