"""The camera-geometry figure of docs/geometry.md and the figures quoted beside it.

Run ``python scripts/geometry_figure.py`` (needs matplotlib, from the ``gui`` extra, and
the webcam photos in ``../shared/data/dot_grids/circles_7x7_webcam``). It

* sets up a hand-held webcam photo of the OpenCV 7 x 7 circle grid with no input (grid,
  pitch, dot size and ROI found automatically), fits the homography and the lens, and
  draws ``docs/images/geometry.png``: the photo with the fitted grid, and the residual
  vectors of the grid fit without and with the lens correction, magnified;
* prints, for each webcam photo, the tilt and the residuals;
* prints the mean-strain errors on generated sequences through a tilted camera and a
  barrel lens, with one scale and with the correction (``--no-synthetic`` skips them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # a file, never a window
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from napari_paperstrain.engine import Parameters, analyze, setup_first_frame
from napari_paperstrain.engine.geometry import (
    estimate_distortion,
    find_grid,
    fit_homography,
    quality_report,
)
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.engine.synth import Camera, Motion, PaperSpec, make_camera_sequence

ROOT = Path(__file__).resolve().parents[1]
WEBCAM = ROOT.parent / "shared" / "data" / "dot_grids" / "circles_7x7_webcam"
OUT = ROOT / "docs" / "images" / "geometry.png"
MAGNIFY = 40.0


def webcam_grid(path: Path):
    """(image, first-frame grid (7, 7, 2) px) with no corners given."""
    image = read_frame(path)
    corners = find_grid(image).corners
    first = setup_first_frame(image, corners, Parameters(base_m=1))
    return image, first.assignment.positions


def _lattice_lines(view, shape: tuple[int, int], n: int = 60) -> list[np.ndarray]:
    """Grid lines (plane mm -> px through ``view``), sampled finely so a lens bends them."""
    rows, cols = shape
    t_r, t_c = np.linspace(0, rows - 1, n), np.linspace(0, cols - 1, n)
    lines = [view(np.column_stack([np.full(n, r), t_c])) for r in range(rows)]
    lines += [view(np.column_stack([t_r, np.full(n, c)])) for c in range(cols)]
    return lines


def _residual_panel(ax, image, grid, residuals, title: str) -> None:
    ax.imshow(image, cmap="gray", vmin=0, vmax=1)
    ok = np.isfinite(residuals).all(-1)
    p, d = grid[ok], residuals[ok] * MAGNIFY
    # Image axes point down: a (row, col) vector is (col, -row) for quiver's (u, v).
    kw = {"angles": "xy", "scale_units": "xy", "scale": 1, "width": 0.004}
    ax.quiver(p[:, 1], p[:, 0], d[:, 1], -d[:, 0], color="tab:red", **kw)
    rms = float(np.sqrt(np.mean(np.sum(residuals[ok] ** 2, axis=-1))))
    ax.set_title(f"{title}\nRMS {rms:.2f} px (vectors x{MAGNIFY:g})", fontsize=10)
    ax.set_axis_off()


def figure(index: int = 5, out: Path = OUT) -> None:
    image, grid = webcam_grid(WEBCAM / f"circles{index}.png")
    raw = fit_homography(grid, 1.0, image.shape)
    lens = estimate_distortion(grid, 1.0, image.shape)
    tilt = lens.homography.tilt_deg()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), dpi=90, constrained_layout=True)
    axes[0].imshow(image, cmap="gray", vmin=0, vmax=1)
    for line in _lattice_lines(
        lambda q: lens.distort(lens.homography.to_image(q)), grid.shape[:2]
    ):
        axes[0].plot(line[:, 1], line[:, 0], color="tab:cyan", lw=0.8)
    axes[0].plot(grid[..., 1].ravel(), grid[..., 0].ravel(), "+", color="tab:orange", ms=6)
    axes[0].set_title(
        f"circles{index}.png: grid found with no input, fitted grid\n"
        f"tilt {tilt.total:.1f} deg, lens k1 {lens.k1:+.3f} "
        f"({lens.max_shift_px(image.shape):.0f} px at the corner)",
        fontsize=10,
    )
    axes[0].set_axis_off()
    _residual_panel(axes[1], image, grid, raw.residuals, "homography alone")
    undistorted = lens.homography.residuals  # in corrected px, shown at the observed dots
    _residual_panel(axes[2], image, grid, undistorted, "homography + lens (k1, k2, p1, p2)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    # A 256-colour PNG, as the other docs images: a third of the true-colour size.
    Image.fromarray(rgb).quantize(256).save(out, optimize=True)
    plt.close(fig)
    print(f"{out.relative_to(ROOT)}: {out.stat().st_size // 1024} KiB")


def webcam_table() -> None:
    print("photo        tilt deg  residual px: homography  + lens   proposed ROI")
    for path in sorted(WEBCAM.glob("circles*.png"), key=lambda p: int(p.stem[7:])):
        try:
            image, grid = webcam_grid(path)
        except ValueError as exc:
            print(f"{path.name:12} not set up: {exc}")
            continue
        report = quality_report(
            grid, 1.0, image.shape, estimate_distortion(grid, 1.0, image.shape)
        )
        print(
            f"{path.name:12} {report['tilt_deg']['total']:8.1f}  {report['residual_raw_px']:22.3f}"
            f"  {report['residual_px']:7.3f}   {grid.shape[0]} x {grid.shape[1]}"
        )


def synthetic_table() -> None:
    """Max mean-strain error (microstrain) over 4 frames, one scale vs the correction."""
    spec = PaperSpec(texture=0.0, noise_sigma=0.002, seed=3)
    height = (spec.n_rows - 1) * spec.pitch_px
    stretch = [
        Motion(np.diag([1 + e, 1 - 0.3 * e]), np.array([-0.45 * e * height, 0.0]))
        for e in np.linspace(0, 0.04, 4)
    ]
    rigid = []
    for f in np.linspace(0, 1, 4):
        a = np.radians(0.3 * f)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        rigid.append(Motion(rot, np.array([12.0, -8.0]) * f))
    cameras = {
        "tilt 5 deg about x": Camera(tilt_x_deg=5.0),
        "tilt 15 deg about x": Camera(tilt_x_deg=15.0),
        "tilt 15 deg about y": Camera(tilt_y_deg=15.0),
        "barrel 1 % at corner": Camera(k1=-0.01),
    }
    print("camera                 motion    one scale  homography  + lens  (microstrain)")
    for name, camera in cameras.items():
        for kind, motions in (("stretch", stretch), ("rigid", rigid)):
            seq = make_camera_sequence(spec, camera, motions)
            errors = []
            for geometry, lens in (("scale", False), ("projective", False), ("projective", True)):
                p = Parameters(spec.res_px_per_mm, dot_mm=spec.dot_mm, geometry=geometry,
                               lens_distortion=lens)  # fmt: skip
                a = analyze(seq.frames, seq.corners, p)
                err = max(
                    np.abs(a.strain.mean_x - seq.true_strain_x).max(),
                    np.abs(a.strain.mean_y - seq.true_strain_y).max(),
                )
                errors.append(err * 1e6)
            print(f"{name:22} {kind:8} {errors[0]:10.1f} {errors[1]:11.1f} {errors[2]:7.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photo", type=int, default=5, help="webcam photo number (5)")
    parser.add_argument("--no-synthetic", action="store_true", help="skip the strain table")
    args = parser.parse_args()
    if not WEBCAM.is_dir():
        raise SystemExit(f"webcam photos not found at {WEBCAM}: the figure needs them")
    figure(args.photo)
    webcam_table()
    if not args.no_synthetic:
        synthetic_table()


if __name__ == "__main__":
    main()
