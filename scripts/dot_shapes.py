"""Do the dots' shapes say the webcam's board was bent? An independent check of issue 6.

Run ``python scripts/dot_shapes.py`` (needs the webcam photos, as
``scripts/lens_models.py``; about ten seconds). The grid fit of photo 13 leaves 0.53 px
that no lens removes, and a sheet bent into a cylinder takes it to 0.28 px
(``lens_models.py`` (d)). That bend was found from the dots' centres. A bend also tilts
the sheet under each dot, which changes the dot's *shape*: a printed circle images as the
ellipse ``J J^T r^2``, with ``J`` the local Jacobian of the mapping from the sheet to the
image. So the shapes are a second witness, blind to how the centres were fitted.

For each photo this fits the flat model (homography + the photo's own lens k1 k2 p1 p2)
and the bent one (the same + the cylinder) to the centres, predicts each dot's ellipse
from each model's Jacobian, and compares it with the ellipse fitted to the dot's sub-pixel
edge points (``lens_models._edge_points``, skimage's ``EllipseModel``). The size of a
dot is blurred and thresholded away, so only its shape is compared: the anisotropy
``((M00 - M11) / tr M, 2 M01 / tr M)`` of each ellipse matrix ``M``. Printed: how much
the bend changes the predicted anisotropy (RMS over the dots, x 1000), and ``beta``, the
fraction of that change the measured shapes show (:func:`bend_in_shapes`).

What it shows: on photo 13 the bend changes the shapes by 0.018 and the measured shapes
show 0.66 +- 0.18 of it, 3.7 standard errors from a flat sheet; photos 1 and 5 need no
bend (0.001 of change) and say nothing. The edge-fitted shapes scatter by 0.03 per dot
(dots 9 to 23 px across, glare), so this supports the bent board without measuring it.

A record of an investigation, not engine code.
"""

from __future__ import annotations

import numpy as np
from lens_models import (
    ENGINE,
    FRAME,
    NAMES,
    _brown,
    _edge_points,
    _start,
    webcam_grid,
)
from scipy import ndimage as ndi
from scipy.optimize import least_squares
from skimage.measure import EllipseModel

from napari_paperstrain.engine.geometry import estimate_distortion


def fit_view(grid: np.ndarray, focal_px: float, bent: bool):
    """``(view, qn, rms)``: plane nodes (normalised) to observed px, fitted to ``grid``."""
    qn, h0 = _start(grid)
    observed = grid.reshape(-1, 2)
    f = focal_px / FRAME.scale
    k = np.diag([f, f, 1.0])
    nl = len(ENGINE)

    def view_of(x: np.ndarray):
        lens = dict(dict.fromkeys(NAMES, 0.0), **dict(zip(ENGINE, x[:nl], strict=True)))
        h = np.append(x[nl : nl + 8], 1.0).reshape(3, 3)
        m = np.linalg.inv(k) @ h
        r3 = np.cross(m[:, 0], m[:, 1])
        r3 *= np.linalg.norm(m[:, 0]) / np.linalg.norm(r3)
        sag = x[-1] if bent else 0.0

        def view(q: np.ndarray) -> np.ndarray:
            pts = np.column_stack([q, np.ones(len(q))]) @ h.T
            pts += np.outer(sag * q[:, 1] ** 2, k @ r3)  # the cylinder (lens_models (d))
            return _brown(pts[:, :2] / pts[:, 2:], lens) * FRAME.scale + FRAME.centre

        return view

    x0 = np.concatenate([np.zeros(nl), h0, [0.0] if bent else []])
    sol = least_squares(
        lambda x: (view_of(x)(qn) - observed).ravel(), x0, method="lm", x_scale="jac"
    )
    norms = np.linalg.norm(sol.fun.reshape(-1, 2), axis=-1)
    return view_of(sol.x), qn, float(np.sqrt(np.mean(norms**2)))


def anisotropy(m: np.ndarray) -> np.ndarray:
    """``((M00 - M11) / tr, 2 M01 / tr)`` of symmetric 2 x 2 matrices (..., 2, 2)."""
    tr = m[..., 0, 0] + m[..., 1, 1]
    return np.stack([(m[..., 0, 0] - m[..., 1, 1]) / tr, 2 * m[..., 0, 1] / tr], axis=-1)


def predicted_shapes(view, qn: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """``J J^T`` of ``view`` at each plane node (central differences)."""
    cols = [(view(qn + eps * e) - view(qn - eps * e)) / (2 * eps) for e in np.eye(2)]
    jac = np.stack(cols, axis=-1)  # (n, 2 image, 2 plane)
    return jac @ jac.transpose(0, 2, 1)


def measured_shapes(image: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The ellipse matrix ``R diag(a^2, b^2) R^T`` fitted to each dot's edge points."""
    img = ndi.gaussian_filter(np.asarray(image, float), 1.0)
    pitch = np.nanmedian(np.linalg.norm(np.diff(grid, axis=1), axis=-1))
    out = []
    for c in grid.reshape(-1, 2):
        model = EllipseModel.from_estimate(_edge_points(img, c, 0.4 * pitch))
        (a, b), t = model.axis_lengths, model.theta
        u, v = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
        out.append(a * a * np.outer(u, u) + b * b * np.outer(v, v))
    return np.array(out)


def bend_in_shapes(measured: np.ndarray, flat: np.ndarray, bent: np.ndarray) -> tuple:
    """How much of the bend's change of the dots' anisotropy the measured shapes show.

    ``beta`` is the least-squares coefficient of ``bent - flat`` in ``measured - flat``
    (each centred: a common offset, such as motion blur, is not the bend's), with its
    standard error from the residual: 1 means the shapes follow the bent sheet, 0 the
    flat one. Returns ``(effect_rms, beta, se)``.
    """
    effect = (bent - flat).ravel()
    miss = (measured - flat - (measured - flat).mean(axis=0)).ravel()
    beta = float(effect @ miss / (effect @ effect))
    resid = miss - beta * effect
    se = float(np.sqrt(resid @ resid / (len(resid) - 3) / (effect @ effect)))
    return float(np.sqrt(np.mean(np.sum((bent - flat) ** 2, axis=-1)))), beta, se


def main() -> None:
    print("photo       fit px flat / bent   bend's shape change x1000   shapes follow it")
    for i in (1, 5, 13):
        image, grid = webcam_grid(i)
        focal = estimate_distortion(grid, 1.0, image.shape).homography.tilt_deg().focal_px
        measured = anisotropy(measured_shapes(image, grid))
        fits = [fit_view(grid, focal, bent) for bent in (False, True)]
        flat, bent = (anisotropy(predicted_shapes(view, qn)) for view, qn, _ in fits)
        effect, beta, se = bend_in_shapes(measured, flat, bent)
        print(
            f"circles{i:<3d}  {fits[0][2]:6.3f} / {fits[1][2]:5.3f}{1000 * effect:22.1f}"
            f"{beta:16.2f} +- {se:.2f}"
        )


if __name__ == "__main__":
    main()
