"""Synthetic sequences seen through a tilted pinhole camera and a distorting lens.

:mod:`.synth` photographs the sample along its normal (the method's assumption). Here
the flat frame-0 view of :mod:`.synth` becomes the *sample plane* (its pixels are
1 / RES mm) and a camera looks at it:

* a pinhole rotated by ``R = Ry(tilt_y) Rx(tilt_x)`` at the distance that keeps RES at
  the image centre, its principal point at the image centre;
* optionally a Brown-Conrady radial lens ``x_d = x (1 + k1 r^2)`` about the image centre,
  ``r`` over the half-diagonal, so ``k1 = -0.01`` is 1 % barrel at the corners.

A dot is still rendered exactly (closed-form spectrum of a disc, PSF and pixel
integration) with :mod:`.synth`'s renderer, using the *local* affine map of the whole
chain at the dot's centre: its Jacobian there times the sample motion. The dot's true
image centre is where the chain maps its centre. The projected dot is not exactly an
ellipse about that point: its second-order shape error moves its centroid by about
``r^2 tan(tilt) / f`` (0.004 px for 3 px dots at 15 deg, f = 600 px), which the rendering
leaves out. Paper texture and fibres are not rendered (a plane wave of the sample is no
plane wave of a perspective image); illumination fall-off and sensor noise are.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from napari_paperstrain.engine.synth._paper import (
    Motion,
    PaperSpec,
    disc_spectrum,
    grid_centres,
    image_centre,
    render_patches,
)

__all__ = ["Camera", "CameraSequence", "camera_map", "make_camera_sequence", "render_camera_frame"]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera tilted from the sample normal, with an optional radial lens.

    Attributes
    ----------
    tilt_x_deg, tilt_y_deg : float
        Rotation of the sample plane about the camera's x (image columns) and y (image
        rows) axes, applied as ``Ry(tilt_y) Rx(tilt_x)``.
    focal_px : float or None
        Focal length in px; the image diagonal (a 53 degree lens) when None.
    k1 : float
        Radial distortion over the half-diagonal (negative: barrel).
    """

    tilt_x_deg: float = 0.0
    tilt_y_deg: float = 0.0
    focal_px: float | None = None
    k1: float = 0.0

    def focal(self, shape: tuple[int, int]) -> float:
        """Focal length in px for an image of ``shape``: the diagonal if ``focal_px`` is None.

        Parameters
        ----------
        shape : (int, int)
            Image shape (rows, cols).

        Returns
        -------
        float
            The focal length, px.
        """
        return float(self.focal_px or np.hypot(*shape))

    def rotation(self) -> np.ndarray:
        """The 3x3 rotation ``Ry(tilt_y) Rx(tilt_x)`` of sample-plane (x, y, z) into the camera.

        Returns
        -------
        ndarray of shape (3, 3)
            The rotation matrix.
        """
        a, b = np.radians(self.tilt_x_deg), np.radians(self.tilt_y_deg)
        rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
        return ry @ rx


def camera_map(spec: PaperSpec, camera: Camera) -> Callable[[np.ndarray], np.ndarray]:
    """The map from sample-plane px (row, col) of the flat view to image (row, col) px.

    Returns a function of (K, 2) points. The flat view's centre lands at the same
    (slightly off-pixel) point of the image, at RES px/mm.

    Parameters
    ----------
    spec : PaperSpec
        The paper and its flat view (shape, RES).
    camera : Camera
        Tilt, focal length and lens.

    Returns
    -------
    callable
        ``mapping(points)``: (K, 2) flat-view (row, col) px to (K, 2) image (row, col) px.
    """
    f = camera.focal(spec.shape)
    pp = (np.asarray(spec.shape, float) - 1) / 2
    centre = image_centre(spec)
    z0 = f / spec.res_px_per_mm  # mm: RES at the centre of the view
    shift = (centre - pp)[::-1] * z0 / f  # (x, y) mm keeping the sub-pixel phase of synth
    rot = camera.rotation()
    half_diag = float(np.hypot(*spec.shape) / 2)

    def mapping(points: np.ndarray) -> np.ndarray:
        s = (np.asarray(points, float) - centre) / spec.res_px_per_mm
        plane = np.stack([s[:, 1], s[:, 0], np.zeros(len(s))], axis=1)  # (x, y, 0) mm
        cam = plane @ rot.T + np.array([shift[0], shift[1], z0])
        uv = f * cam[:, :2] / cam[:, 2:3]  # (x, y) px from the principal point
        if camera.k1:
            r2 = np.sum((uv / half_diag) ** 2, axis=1, keepdims=True)
            uv = uv * (1 + camera.k1 * r2)
        return uv[:, ::-1] + pp

    return mapping


def _jacobians(
    mapping: Callable[[np.ndarray], np.ndarray], points: np.ndarray, step: float = 1e-3
) -> np.ndarray:
    """d(image)/d(plane) at each point, (K, 2, 2), by central differences (the map is
    smooth on the scale of a pixel, so the truncation error is ~1e-9)."""
    cols = []
    for e in (np.array([step, 0.0]), np.array([0.0, step])):
        cols.append((mapping(points + e) - mapping(points - e)) / (2 * step))
    return np.stack(cols, axis=-1)


def render_camera_frame(
    spec: PaperSpec,
    camera: Camera,
    motion: Motion | None = None,
    frame_index: int = 0,
) -> np.ndarray:
    """One frame of the sample moved by ``motion`` (in the sample plane), through ``camera``.

    Parameters
    ----------
    spec : PaperSpec
        The paper and its flat view.
    camera : Camera
        The camera.
    motion : Motion, optional
        The sample's motion in the sample plane (none by default).
    frame_index : int, optional
        Index of the frame, which seeds its sensor noise.

    Returns
    -------
    ndarray of spec.shape, float32 in [0, 1]
    """
    motion = motion or Motion()
    mapping = camera_map(spec, camera)
    plane = motion.apply(grid_centres(spec).reshape(-1, 2), image_centre(spec))
    centres = mapping(plane)
    local = _jacobians(mapping, plane) @ np.asarray(motion.matrix, float)
    m, n = spec.shape
    image = np.full((m, n), spec.paper_level, dtype=float)
    r = spec.dot_radius_px
    size = int(2 * np.ceil(np.abs(local).max() * r + 5 * spec.blur_px + 3))
    discs = [disc_spectrum(r, a, -spec.dot_contrast) for a in local]

    def spectrum(ky: np.ndarray, kx: np.ndarray, idx: np.ndarray) -> np.ndarray:
        # Each dot has its own local affine map: one closed-form disc spectrum per dot.
        return np.concatenate([discs[i](ky, kx, None) for i in idx], axis=0)

    render_patches(image, centres, size, spec.blur_px, spectrum)
    if spec.falloff:
        yy, xx = np.mgrid[0:m, 0:n]
        r2 = ((yy - m / 2) ** 2 + (xx - n / 2) ** 2) / ((m / 2) ** 2 + (n / 2) ** 2)
        image *= 1 - spec.falloff * r2
    if spec.noise_sigma:
        rng = np.random.default_rng([spec.seed, frame_index, 7])
        image += rng.normal(scale=spec.noise_sigma, size=image.shape)
    return np.clip(image, 0, 1).astype(np.float32)


@dataclass
class CameraSequence:
    """A sequence through a camera and its truth.

    Attributes
    ----------
    frames : list of ndarray
    corners : ndarray (4, 2)
        The four corner dots of frame 0 in the image (row, col) px, TL, TR, BR, BL.
    true_positions : ndarray (F, R, C, 2)
        True image centres (row, col) px of every dot.
    true_mm : ndarray (F, R, C, 2)
        True sample-plane (y, x) mm, from frame 0's top-left dot, along the flat view's
        axes: what :meth:`~.geometry.GridHomography.to_plane` should give when
        ``spec.angle_deg`` is 0.
    true_strain_x, true_strain_y : ndarray (F,)
        Eq. 8 strains of the sample motion (``matrix - 1`` on the diagonal).
    spec : PaperSpec
        The paper and its flat view.
    camera : Camera
        The camera it is photographed through.
    motions : list of Motion
        The sample's motion per frame, in the sample plane.
    """

    frames: list[np.ndarray]
    corners: np.ndarray
    true_positions: np.ndarray
    true_mm: np.ndarray
    true_strain_x: np.ndarray
    true_strain_y: np.ndarray
    spec: PaperSpec
    camera: Camera
    motions: list[Motion]


def make_camera_sequence(spec: PaperSpec, camera: Camera, motions: list[Motion]) -> CameraSequence:
    """Render ``motions`` of the sample through ``camera`` with their truth.

    Parameters
    ----------
    spec : PaperSpec
        The paper and its flat view.
    camera : Camera
        The camera.
    motions : list of Motion
        The sample's motion per frame, in the flat view's px.

    Returns
    -------
    CameraSequence
        Frames, corners and the truth in the image and in the sample plane.
    """
    mapping = camera_map(spec, camera)
    g0 = grid_centres(spec)
    centre = image_centre(spec)
    plane = np.stack([mo.apply(g0.reshape(-1, 2), centre).reshape(g0.shape) for mo in motions])
    truth = mapping(plane.reshape(-1, 2)).reshape(plane.shape)
    frames = [render_camera_frame(spec, camera, mo, i) for i, mo in enumerate(motions)]
    corners = np.array([truth[0, 0, 0], truth[0, 0, -1], truth[0, -1, -1], truth[0, -1, 0]])
    return CameraSequence(
        frames=frames,
        corners=corners,
        true_positions=truth,
        true_mm=(plane - g0[0, 0]) / spec.res_px_per_mm,
        true_strain_x=np.array([mo.matrix[1, 1] - 1.0 for mo in motions]),
        true_strain_y=np.array([mo.matrix[0, 0] - 1.0 for mo in motions]),
        spec=spec,
        camera=camera,
        motions=motions,
    )
