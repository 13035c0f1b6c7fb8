"""Step 1's "Propose ROI": corners found on frame 0 land in the ROI layer."""

from __future__ import annotations

import numpy as np
import pytest

from napari_paperstrain.engine.grid import order_corners
from napari_paperstrain.gui import ROI_LAYER
from napari_paperstrain.gui._qt.propose import add_propose_button

pytestmark = pytest.mark.gui


def test_propose_button_puts_the_grid_corners_in_the_roi(make_napari_viewer, qtbot, short_demo):
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    viewer = make_napari_viewer()
    viewer.add_image(np.stack(short_demo.frames), name="frames", contrast_limits=[0, 1])
    widget = PaperStrainWidget(viewer)
    assert widget.state.corners is None
    button = add_propose_button(widget.roi)
    button.click()
    qtbot.waitUntil(lambda: widget.state.corners is not None and button.isEnabled(), timeout=60000)
    # The demo's corner dots, to the sub-pixel centre (texture moves a centre ~0.05 px).
    np.testing.assert_allclose(widget.state.corners, order_corners(short_demo.corners), atol=0.2)
    assert len(viewer.layers[ROI_LAYER].data) == 4
    assert "15 x 12 dots" in widget.roi.status.text()


def test_propose_on_a_blank_frame_says_why(make_napari_viewer, qtbot):
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    viewer = make_napari_viewer()
    viewer.add_image(np.full((3, 120, 160), 0.8, np.float32), name="blank")
    widget = PaperStrainWidget(viewer)
    button = add_propose_button(widget.roi)
    button.click()
    qtbot.waitUntil(lambda: "Propose ROI: no grid" in widget.roi.status.text(), timeout=60000)
    assert widget.state.corners is None
