"""Sample data, and step 1: the ROI corners are ordered and drawn as they are edited."""

from __future__ import annotations

import numpy as np
import pytest

from napari_paperstrain.engine.grid import order_corners
from napari_paperstrain.gui import ROI_LAYER, ROI_SHAPE_LAYER

pytestmark = pytest.mark.gui


def test_sample_data_opens_stack_and_corners(demo_viewer, demo):
    image = demo_viewer.layers["Demo tensile test"]
    assert image.data.shape == (len(demo.frames), *demo.frames[0].shape)
    np.testing.assert_array_equal(image.data[3], demo.frames[3])
    corners = demo_viewer.layers[ROI_LAYER]
    np.testing.assert_allclose(corners.data, demo.corners)


def test_corners_in_any_order_give_the_ordered_quadrilateral(make_napari_viewer, demo):
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    viewer = make_napari_viewer()
    viewer.add_image(np.stack(demo.frames), name="frames")
    widget = PaperStrainWidget(viewer)
    roi = widget.roi
    roi.start_picking()
    layer = viewer.layers[ROI_LAYER]
    assert layer.mode == "add" and viewer.dims.current_step[0] == 0
    clicks = demo.corners[[2, 0, 3, 1]]  # the user clicks in no particular order
    for i, point in enumerate(clicks[:3]):
        layer.add(point)
        assert widget.state.corners is None
        assert f"{i + 1} of 4" in roi.status.text()
    layer.add(clicks[3])
    expected = order_corners(demo.corners)
    np.testing.assert_allclose(widget.state.corners, expected)
    np.testing.assert_allclose(widget.state.corners[0], demo.corners[0])  # top-left first
    shape = viewer.layers[ROI_SHAPE_LAYER]
    assert shape.shape_type == ["polygon"]
    np.testing.assert_allclose(shape.data[0], expected)

    # Dragging a corner (napari sets the data and emits a data event) redraws the ROI.
    moved = layer.data.copy()
    k = int(np.argmin(np.hypot(*(moved - demo.corners[2]).T)))
    moved[k] += (3.0, -2.0)
    layer.data = moved
    np.testing.assert_allclose(shape.data[0][2], demo.corners[2] + (3.0, -2.0))
    assert shape.shape_type == ["polygon"]

    # Three collinear points and a fourth: not a quadrilateral, said in one line.
    layer.data = np.array([[10.0, 10.0], [10.0, 50.0], [10.0, 90.0], [10.0, 130.0]])
    assert widget.state.corners is None
    assert "convex quadrilateral" in roi.status.text()
    assert len(shape.data) == 0
    roi.clear()
    assert len(layer.data) == 0 and widget.state.corners is None
    assert widget.tune.status.text() == "Set the ROI to preview the dots."

    # A corner off the frame: the label says so, it does not describe a good ROI.
    off = demo.corners.copy()
    off[0] = (-80.0, -80.0)
    layer.data = off
    assert roi.status.text().startswith("ROI top-left corner (row -80, col -80) is off the")


def test_frames_combo_lists_only_frame_stacks(analysis_widget, demo_viewer):
    combo = analysis_widget.roi.image_combo
    names = [combo.itemText(i) for i in range(combo.count())]
    assert names == ["Demo tensile test"]
    assert analysis_widget.state.image_layer is demo_viewer.layers["Demo tensile test"]


def test_removing_every_layer_leaves_none(analysis_widget, demo_viewer, qtbot):
    qtbot.waitUntil(lambda: analysis_widget.state.first is not None, timeout=10000)
    demo_viewer.layers.clear()  # what closing the viewer does, layer by layer
    assert len(demo_viewer.layers) == 0
    assert analysis_widget.state.image_layer is None and analysis_widget.state.corners is None
