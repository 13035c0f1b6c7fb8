"""Generated sequences of what goes wrong in real tests: occlusions, jumps and a tear.

Each builds on :mod:`.synth` (frames rendered from the continuous scene, with exactly
known dot centres) and returns a :class:`~.synth.SyntheticSequence` whose
``true_positions`` stay exact. The events are painted on the rendered frames:

* a *speck* hides a dot completely: a soft disc of the paper's own brightness over it,
  as a flake of paper fluff or a reflection would;
* a *fibre* crosses a dot: a thin dark thread (Gaussian profile) through the dot, off
  its centre, so that the dot stays dark but stops being symmetric;
* a *jump* moves the whole sample by several pitches between two frames, and it stays
  moved (the camera was bumped);
* *skipped frames* of a tensile test: the strain steps, so one end of a long sample
  moves by most of a pitch while the other stays;
* a *tear* separates the sample between two rows of dots: from the tear frame on, the
  part above moves up by a growing gap that shows the dark background behind it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from napari_paperstrain.engine.synth._paper import (
    Motion,
    PaperSpec,
    SyntheticSequence,
    draw_scene,
    grid_centres,
    image_centre,
    motion_series,
    render_frame,
)

__all__ = [
    "Occlusion",
    "jump_sequence",
    "occlusion_sequence",
    "skipped_sequence",
    "tear_sequence",
]

#: The sample of these sequences: a textured paper with sensor noise, 12 x 16 dots.
EVENT_SPEC = PaperSpec(
    shape=(400, 500),
    res_px_per_mm=22.0,
    dot_mm=0.25,
    n_rows=12,
    n_cols=16,
    texture=0.02,
    noise_sigma=0.004,
    seed=5,
)


@dataclass(frozen=True)
class Occlusion:
    """Something over the dot of ``node`` = (grid_row, grid_col) in ``frames``.

    ``kind`` is ``"speck"`` (hides the dot) or ``"fibre"`` (crosses it off-centre).

    Attributes
    ----------
    node : (int, int)
        The covered dot, (grid_row, grid_col).
    frames : tuple of int
        The frames in which it is covered.
    kind : str
        ``"speck"`` or ``"fibre"``.
    """

    node: tuple[int, int]
    frames: tuple[int, ...]
    kind: str = "speck"


def _paint_speck(image: np.ndarray, centre: np.ndarray, radius: float, level: float) -> None:
    yy, xx = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    r = np.hypot(yy - centre[0], xx - centre[1])
    # Soft-edged (1 px logistic) so that it adds no sharp maximum of its own.
    cover = 1.0 / (1.0 + np.exp(np.clip((r - radius) / 0.7, -60, 60)))
    image[:] = image * (1 - cover) + level * cover


def _paint_fibre(
    image: np.ndarray,
    centre: np.ndarray,
    direction: ArrayLike,
    offset: float,
    length: float,
    contrast: float,
    width: float = 0.7,
) -> None:
    yy, xx = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    u = np.asarray(direction, float) / np.hypot(*direction)
    normal = np.array([-u[1], u[0]])
    rel = np.stack([yy - centre[0], xx - centre[1]], axis=-1)
    along = rel @ u
    across = rel @ normal - offset
    inside = np.clip(0.5 * length - np.abs(along), 0, 1)
    image[:] = image * (1 - contrast * inside * np.exp(-0.5 * (across / width) ** 2))


def _tensile(n_frames: int, max_strain: float) -> list[Motion]:
    return motion_series("tensile", n_frames, max_strain)


def _truth(spec: PaperSpec, motions: list[Motion]) -> np.ndarray:
    g0 = grid_centres(spec)
    c = image_centre(spec)
    return np.stack([m.apply(g0.reshape(-1, 2), c).reshape(g0.shape) for m in motions])


def _sequence(
    spec: PaperSpec,
    frames: list[np.ndarray],
    motions: list[Motion],
    truth: np.ndarray,
    roi: tuple[slice, slice] | None = None,
) -> SyntheticSequence:
    g0 = truth[0] if roi is None else truth[0][roi]
    corners = np.array([g0[0, 0], g0[0, -1], g0[-1, -1], g0[-1, 0]])
    sy = np.array([m.matrix[0, 0] - 1.0 for m in motions])
    sx = np.array([m.matrix[1, 1] - 1.0 for m in motions])
    return SyntheticSequence(frames, corners, truth, motions, spec, sx, sy, 0.25)


def occlusion_sequence(
    occlusions: tuple[Occlusion, ...],
    n_frames: int = 12,
    max_strain: float = 0.02,
    spec: PaperSpec = EVENT_SPEC,
) -> SyntheticSequence:
    """A tensile test in which specks and fibres cover some dots in some frames.

    Parameters
    ----------
    occlusions : tuple of Occlusion
        What covers which dot in which frames.
    n_frames : int, optional
        Frames of the test.
    max_strain : float, optional
        Strain of the last frame along the rows (Poisson's ratio 0.25 across).
    spec : PaperSpec, optional
        The paper and its view.

    Returns
    -------
    SyntheticSequence
        The frames with their truth (Poisson's ratio 0.25).

    Raises
    ------
    ValueError
        An occlusion of unknown ``kind``.
    """
    motions = _tensile(n_frames, max_strain)
    scene = draw_scene(spec)
    truth = _truth(spec, motions)
    frames = []
    for i, m in enumerate(motions):
        image = render_frame(spec, m, i, scene).astype(float)
        for occ in occlusions:
            if i not in occ.frames:
                continue
            centre = truth[i][occ.node]
            if occ.kind == "speck":
                _paint_speck(image, centre + 0.3, 0.32 * spec.pitch_px, spec.paper_level)
            elif occ.kind == "fibre":
                offset = 0.45 * spec.dot_radius_px
                _paint_fibre(image, centre, (1.0, 0.6), offset, spec.pitch_px, 0.45)
            else:
                raise ValueError(f"unknown occlusion kind {occ.kind!r}")
        frames.append(np.clip(image, 0, 1).astype(np.float32))
    return _sequence(spec, frames, motions, truth)


def jump_sequence(
    jump_px: tuple[float, float],
    jump_frame: int = 5,
    n_frames: int = 9,
    max_strain: float = 0.01,
    spec: PaperSpec = EVENT_SPEC,
    roi_margin: int = 0,
) -> SyntheticSequence:
    """A tensile test in which the whole sample jumps by ``jump_px`` at ``jump_frame``.

    With ``roi_margin`` > 0 the ROI (``corners``) leaves that many rows and columns of
    printed dots outside on every side, so that the dots alone cannot tell a jump of
    whole pitches from no jump; ``true_positions`` still holds the whole printed grid.

    Parameters
    ----------
    jump_px : (float, float)
        The jump (row, col) px, kept in every later frame.
    jump_frame : int, optional
        The first frame after the jump.
    n_frames : int, optional
        Frames of the test.
    max_strain : float, optional
        Strain of the last frame along the rows (Poisson's ratio 0.25 across).
    spec : PaperSpec, optional
        The paper and its view.
    roi_margin : int, optional
        Rows and columns of printed dots left outside the ROI on every side.

    Returns
    -------
    SyntheticSequence
        The frames with their truth (Poisson's ratio 0.25).
    """
    motions = [
        replace(m, offset=np.asarray(m.offset) + (np.asarray(jump_px) if i >= jump_frame else 0))
        for i, m in enumerate(_tensile(n_frames, max_strain))
    ]
    scene = draw_scene(spec)
    frames = [render_frame(spec, m, i, scene) for i, m in enumerate(motions)]
    roi = None
    if roi_margin:
        k = roi_margin
        roi = (slice(k, spec.n_rows - k), slice(k, spec.n_cols - k))
    return _sequence(spec, frames, motions, _truth(spec, motions), roi)


#: A long sample seen whole (40 x 18 dots at 12 px/mm): a strain step moves its top
#: rows by most of a pitch while the bottom row stays.
TALL_SPEC = PaperSpec(
    shape=(520, 260),
    res_px_per_mm=12.0,
    dot_mm=0.3,
    n_rows=40,
    n_cols=18,
    texture=0.02,
    noise_sigma=0.004,
    seed=9,
)


def skipped_sequence(
    kept: tuple[int, ...] = (0, 1, 2, 3, 4, 12, 13, 14),
    n_frames: int = 21,
    max_strain: float = 0.05,
    spec: PaperSpec = TALL_SPEC,
) -> SyntheticSequence:
    """A tensile test with its bottom jaw fixed, of which only the frames ``kept`` remain.

    With the defaults frames 5 to 11 are missing: the strain steps from 1 % to 3 % and
    the top row moves 0.78 pitch between two frames, the bottom row not at all.

    Parameters
    ----------
    kept : tuple of int, optional
        The frames that remain, in order.
    n_frames : int, optional
        Frames of the whole test.
    max_strain : float, optional
        Strain of the whole test's last frame along the rows (Poisson's ratio 0.25 across).
    spec : PaperSpec, optional
        The paper and its view.

    Returns
    -------
    SyntheticSequence
        The frames with their truth (Poisson's ratio 0.25).
    """
    span = (spec.n_rows - 1) * spec.pitch_px
    motions = [
        replace(m, offset=np.array([-(m.matrix[0, 0] - 1) * 0.5 * span, 0.0]))
        for m in _tensile(n_frames, max_strain)
    ]
    motions = [motions[i] for i in kept]
    scene = draw_scene(spec)
    frames = [render_frame(spec, m, i, scene) for i, m in zip(kept, motions, strict=True)]
    return _sequence(spec, frames, motions, _truth(spec, motions))


def tear_sequence(
    tear_frame: int = 6,
    tear_row: int = 6,
    gap_px: float = 9.0,
    n_frames: int = 9,
    max_strain: float = 0.02,
    spec: PaperSpec = EVENT_SPEC,
) -> SyntheticSequence:
    """A tensile test that tears between dot rows ``tear_row - 1`` and ``tear_row``.

    From ``tear_frame`` on, the material above the tear moves up by ``gap_px`` more in
    every frame (the jaw pulls the free half away); the gap shows a dark background.
    ``true_positions`` holds each half's dots where they are.

    Parameters
    ----------
    tear_frame : int, optional
        The first frame with the tear open.
    tear_row : int, optional
        The tear runs between dot rows ``tear_row - 1`` and ``tear_row``.
    gap_px : float, optional
        How far the upper half moves up in each frame from ``tear_frame`` on, px.
    n_frames : int, optional
        Frames of the test.
    max_strain : float, optional
        Strain of the last frame along the rows (Poisson's ratio 0.25 across).
    spec : PaperSpec, optional
        The paper and its view.

    Returns
    -------
    SyntheticSequence
        The frames with their truth (Poisson's ratio 0.25).
    """
    motions = _tensile(n_frames, max_strain)
    scene = draw_scene(spec)
    c = image_centre(spec)
    g0 = grid_centres(spec)
    # The crack in the material: midway between the two rows of dots.
    crack = 0.5 * (g0[tear_row - 1, 0, 0] + g0[tear_row, 0, 0])
    frames, truth = [], []
    yy = np.arange(spec.shape[0], dtype=float)[:, None]
    for i, m in enumerate(motions):
        lower = render_frame(spec, m, i, scene)
        pos = m.apply(g0.reshape(-1, 2), c).reshape(g0.shape)
        if i < tear_frame:
            frames.append(lower)
            truth.append(pos)
            continue
        lift = np.array([-gap_px * (i - tear_frame + 1), 0.0])
        upper_motion = replace(m, offset=np.asarray(m.offset) + lift)
        upper = render_frame(spec, upper_motion, i, scene)
        # The crack's image row in each half (the motions are axis-aligned stretches).
        edge_lower = m.apply(np.array([[crack, c[1]]]), c)[0, 0]
        edge_upper = edge_lower + lift[0]
        image = np.where(yy < edge_upper, upper, np.where(yy >= edge_lower, lower, 0.12))
        frames.append(image.astype(np.float32))
        pos = pos.copy()
        pos[:tear_row] += lift
        truth.append(pos)
    return _sequence(spec, frames, motions, np.stack(truth))
