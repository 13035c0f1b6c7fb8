"""ROI corners and the first-frame grid assignment."""

import itertools

import numpy as np
import pytest

import napari_paperstrain.engine.detect._dots as dots
from napari_paperstrain.engine import Parameters, setup_first_frame, synth
from napari_paperstrain.engine.grid import (
    Corrections,
    assign_grid,
    grid_shape,
    order_corners,
    snap_corners,
)

SQUARE = np.array([[10.0, 10.0], [10.0, 90.0], [70.0, 90.0], [70.0, 10.0]])


@pytest.mark.parametrize("perm", list(itertools.permutations(range(4))))
def test_order_corners_any_click_order(perm):
    np.testing.assert_array_equal(order_corners(SQUARE[list(perm)]), SQUARE)


@pytest.mark.parametrize(
    "bad",
    [
        np.array([[0, 0], [0, 10], [0, 20], [0, 30.0]]),  # collinear
        np.array([[0, 0], [0, 0], [10, 10], [10, 0.0]]),  # repeated
        np.zeros((3, 2)),
    ],
)
def test_order_corners_rejects_degenerate_rois(bad):
    with pytest.raises(ValueError, match="corner"):
        order_corners(bad)


def test_grid_shape_from_pitch():
    assert grid_shape(SQUARE, 10.0) == (7, 9)


def _first_frame(spec):
    img = synth.render_frame(spec)
    det = dots.detect_dots(img, spec.res_px_per_mm, spec.dot_mm)
    g = synth.grid_centres(spec)
    return img, det, g


def test_assignment_discards_fibres_and_dots_outside_the_roi():
    spec = synth.PaperSpec(n_fibres=30, seed=2, angle_deg=4.0)
    _, det, g = _first_frame(spec)
    # An ROI one dot inside the printed grid: the outer ring must be left out.
    corners = np.array([g[1, 1], g[1, -2], g[-2, -2], g[-2, 1]])
    a = assign_grid(order_corners(corners), det.positions, spec.pitch_px)
    assert a.valid.shape == (spec.n_rows - 2, spec.n_cols - 2)
    assert a.valid.all()
    # Each node holds its own dot: a fibre across a dot may pull its centre (the paper's
    # stated limit) but never makes a node take a fibre or a neighbour.
    err = np.linalg.norm(a.positions - g[1:-1, 1:-1], axis=-1)
    assert err.max() < 0.25 * spec.pitch_px
    assert np.mean(err < 0.15) > 0.8


def test_missing_dot_is_reported_not_invented():
    spec = synth.PaperSpec(texture=0.0)
    _, det, g = _first_frame(spec)
    keep = np.linalg.norm(det.positions - g[4, 5], axis=1) > 3
    corners = order_corners(np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]]))
    a = assign_grid(corners, det.positions[keep], spec.pitch_px)
    assert a.missing == [(4, 5)]
    assert np.isnan(a.positions[4, 5]).all()


def test_snap_corners_rejects_a_click_off_the_dots():
    spec = synth.PaperSpec(texture=0.0)
    _, det, g = _first_frame(spec)
    corners = np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0] + 0.5 * spec.pitch_px])
    with pytest.raises(ValueError, match=r"bottom-left corner .* is not on a dot"):
        snap_corners(order_corners(corners), det.positions, spec.pitch_px)


def test_corrections_delete_and_force_nodes():
    spec = synth.PaperSpec(texture=0.0)
    img = synth.render_frame(spec)
    g = synth.grid_centres(spec)
    corners = np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]])
    params = Parameters(res_px_per_mm=spec.res_px_per_mm, dot_mm=spec.dot_mm)
    moved_click = g[3, 3] + np.array([1.5, -1.0])  # a rough click near the right dot
    corr = Corrections(deleted=((2, 2),), forced=((3, 3, *moved_click),))
    first = setup_first_frame(img, corners, params, corr)
    a = first.assignment
    assert not a.valid[2, 2] and a.valid.sum() == spec.n_rows * spec.n_cols - 1
    # The forced click is refined onto the dot.
    np.testing.assert_allclose(a.positions[3, 3], g[3, 3], atol=0.01)


def test_corners_within_a_quarter_pitch_give_the_same_grid():
    rng = np.random.default_rng(4)
    spec = synth.PaperSpec(angle_deg=-6.0)
    img = synth.render_frame(spec)
    g = synth.grid_centres(spec)
    corners = np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]])
    params = Parameters(res_px_per_mm=spec.res_px_per_mm, dot_mm=spec.dot_mm)
    jitter = rng.uniform(-0.17, 0.17, (4, 2)) * spec.pitch_px
    a = setup_first_frame(img, corners + jitter, params).assignment
    assert a.valid.all()
    np.testing.assert_allclose(a.positions, g, atol=0.15)


@pytest.mark.parametrize(
    ("corners", "match"),
    [
        (np.array([[-5, 10], [-5, 300], [300, 300], [300, 10.0]]), "outside"),
        (np.array([[50, 50], [50, 100], [50, 150], [50, 200.0]]), "convex"),
    ],
)
def test_bad_rois_give_one_line_errors(corners, match):
    spec = synth.PaperSpec()
    img = synth.render_frame(spec)
    with pytest.raises(ValueError, match=match) as info:
        setup_first_frame(img, corners, Parameters(res_px_per_mm=24.0, dot_mm=0.25))
    assert "\n" not in str(info.value)


def test_too_few_dots_for_the_base():
    spec = synth.PaperSpec()
    img = synth.render_frame(spec)
    g = synth.grid_centres(spec)
    corners = np.array([g[0, 0], g[0, 3], g[3, 3], g[3, 0]])
    with pytest.raises(ValueError, match="too few for a strain base"):
        setup_first_frame(img, corners, Parameters(res_px_per_mm=24.0, dot_mm=0.25, base_m=2))


def _narrow_fibrous_paper(**changes) -> synth.SyntheticSequence:
    """A 10 x 6 grid filling most of a small frame: few pitches across the ROI."""
    spec = synth.PaperSpec(
        shape=(344, 225), res_px_per_mm=25.0, dot_mm=0.25, n_rows=10, n_cols=6, seed=5
    )
    spec = synth.PaperSpec(**{**spec.__dict__, **changes})
    return synth.make_sequence(spec, synth.motion_series("tensile", 1, 0.0))


def test_a_narrow_roi_gives_the_resolution():
    # Six dots across: the spectral peaks of the short direction are broad and weak.
    seq = _narrow_fibrous_paper()
    first = setup_first_frame(seq.frames[0], seq.corners, Parameters())
    assert first.res_px_per_mm == pytest.approx(25.0, rel=2e-3)
    assert first.assignment.valid.shape == (10, 6)


def test_fibres_along_the_roi_edges_do_not_add_rows_or_columns():
    seq = _narrow_fibrous_paper(n_fibres=20)
    first = setup_first_frame(seq.frames[0], seq.corners, Parameters(res_px_per_mm=25.0))
    assert first.assignment.valid.shape == (10, 6)


def test_a_fibre_beside_an_undetected_dot_is_not_taken_for_it():
    # Dots of 0.1 pitch with fibres close by: some fibres make maxima a quarter to half a
    # pitch off the node, beside a dot. The node takes the dot or is reported missing.
    spec = synth.PaperSpec(
        shape=(331, 229),
        res_px_per_mm=20.825,
        dot_mm=0.103,
        n_rows=12,
        n_cols=8,
        blur_px=0.988,
        dot_contrast=0.56,
        texture=0.0227,
        n_fibres=3,
        falloff=0.218,
        noise_sigma=0.0033,
        seed=421188,
    )
    seq = synth.make_sequence(spec, synth.motion_series("tensile", 1, 0.0))
    first = setup_first_frame(seq.frames[0], seq.corners, Parameters(res_px_per_mm=20.825))
    a = first.assignment
    err = np.linalg.norm(a.positions - seq.true_positions[0], axis=-1)
    # A dot merged with its fibre is pulled by up to 2.3 px (0.11 pitch) but is still
    # its dot; the fibre's own maxima, once taken, were 6 and 10 px off.
    assert np.all(err[a.valid] < 0.15 * spec.pitch_px)
    assert (~a.valid).sum() <= 4


@pytest.mark.parametrize(("offset", "taken"), [(0.15, True), (0.35, False), (0.6, False)])
def test_a_maximum_off_a_dotless_node_is_taken_only_close_to_it(offset, taken):
    # A clean 10 x 8 grid (0.05 px of jitter) whose node (4, 3) lost its dot, with one
    # maximum (a fibre) `offset` pitches off that node. Once the nodes are refitted the
    # dots sit within 0.2 pitch of them (six robust sigmas, at least 0.2 pitch), so a
    # maximum 0.35 pitch off is a fibre, not the dot; 0.6 pitch is past the half-pitch
    # seed radius too. Close by, it is the dot.
    pitch = 20.0
    jitter = np.random.default_rng(0).normal(0, 0.05, (10, 8, 2))
    g = np.stack(np.meshgrid(np.arange(10.0), np.arange(8.0), indexing="ij"), -1) * pitch
    g = g + 30 + jitter
    flat = g.reshape(-1, 2)
    keep = np.ones(len(flat), bool)
    keep[4 * 8 + 3] = False
    fibre = g[4, 3] + np.array([offset * pitch, 0.0])
    corners = order_corners(np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]]))
    a = assign_grid(corners, np.vstack([flat[keep], fibre]), pitch)
    assert a.valid.sum() == 79 + taken
    assert a.missing == ([] if taken else [(4, 3)])
