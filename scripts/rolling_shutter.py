"""Is photo 13's residual a rolling shutter? The webcam turning while its rows are read.

Run ``python scripts/rolling_shutter.py`` (needs the webcam photos, as
``scripts/lens_models.py``; a few seconds). A webcam reads its rows one after another, so
a hand turning it during the readout sees each row from a slightly different pose: the
image of the row at ``tau`` (image height = 1, centre = 0) is turned by ``tau * w``
(small rotation ``w``, rad per frame, about the camera's x, y and optical axes, through
the pinhole of focal length ``f``). This fits that rotation with the homography, with
the photo's own lens (k1 k2 p1 p2) and with the lens photos 1 and 5 agree on, and prints
RMS / max residual (px) and ``w``.

A record of an investigation, not engine code. What it shows (docs/geometry.md):
with its own lens, photo 13 gets to 0.28 px with the turn about the optical axis alone,
but that needs 0.17 rad (10 deg) of turn during one readout, 300 deg/s for a 33 ms
readout; with the lens of photos 1 and 5 the turn gains nothing (0.75 to 0.74 px). So
the rotation acts as one more lens term, not as a motion of the camera.
"""

from __future__ import annotations

import numpy as np
from lens_models import (
    ENGINE,
    FRAME,
    NAMES,
    _brown,
    _start,
    apply_homography,
    fit_lens,
    webcam_grid,
)
from scipy.optimize import least_squares

from napari_paperstrain.engine.geometry import estimate_distortion


def fit_rolling(
    grid: np.ndarray, focal_px: float, axes: int, lens: dict | None = None
) -> tuple[float, float, np.ndarray]:
    """(RMS, max) px and the turn ``w`` of the homography + rolling shutter fit.

    ``axes``: 0 (no turn), 1 (about the optical axis) or 3 (about all three); ``lens``:
    fixed, or None to fit k1 k2 p1 p2 with the rest.
    """
    qn, h0 = _start(grid)
    observed = grid.reshape(-1, 2)
    n_lens = 0 if lens is not None else len(ENGINE)
    f = focal_px / FRAME.scale

    def view(x: np.ndarray) -> np.ndarray:
        k = lens or dict(dict.fromkeys(NAMES, 0.0), **dict(zip(ENGINE, x[:n_lens], strict=True)))
        u = apply_homography(np.append(x[n_lens : n_lens + 8], 1.0).reshape(3, 3), qn)
        w = np.zeros(3)
        w[3 - axes :] = x[n_lens + 8 :]
        tau = u[:, 0] * FRAME.scale / FRAME.shape[0]
        ray = np.stack([u[:, 1], u[:, 0], np.full(len(u), f)], axis=-1)  # (x, y, f)
        ray = ray + tau[:, None] * np.cross(w, ray)
        ideal = f * np.stack([ray[:, 1], ray[:, 0]], axis=-1) / ray[:, 2:]
        return _brown(ideal, k) * FRAME.scale + FRAME.centre

    x0 = np.concatenate([np.zeros(n_lens), h0, np.zeros(axes)])
    sol = least_squares(lambda x: (view(x) - observed).ravel(), x0, method="lm", x_scale="jac")
    norms = np.linalg.norm(sol.fun.reshape(-1, 2), axis=-1)
    return float(np.sqrt(np.mean(norms**2))), float(norms.max()), sol.x[n_lens + 8 :]


def main() -> None:
    data = {i: webcam_grid(i) for i in (1, 5, 13)}
    lens15 = fit_lens([data[1][1], data[5][1]], ENGINE).lens
    for i, (image, grid) in data.items():
        focal = estimate_distortion(grid, 1.0, image.shape).homography.tilt_deg().focal_px
        print(f"circles{i} (f {focal:.0f} px)")
        for name, lens in (("own lens", None), ("lens of 1 and 5", lens15)):
            cells = []
            for axes in (0, 1, 3):
                rms, big, w = fit_rolling(grid, focal, axes, lens)
                turn = " ".join(f"{v:+.3f}" for v in w)
                cells.append(f"{rms:.3f}/{big:.3f}" + (f" (w {turn})" if axes else ""))
            print(f"  {name:16s} none {cells[0]}  optical axis {cells[1]}  all {cells[2]}")


if __name__ == "__main__":
    main()
