"""Fixtures of the GUI tests: the demo sequence, as arrays and as a folder of TIFFs.

``make_napari_viewer`` and ``qtbot`` come from the napari and pytest-qt plugins, and
``shared_data`` (the real RAW files) from ``tests/conftest.py``. Run these tests under
``xvfb-run`` (offscreen Qt crashes napari's image layer on this machine).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tifffile

from napari_paperstrain.engine.synth import demo_sequence


@pytest.fixture(autouse=True)
def _no_worker_left_running():
    """After each GUI test, wait for the thread_workers it started (previews, tracking).

    A worker still running when pytest exits aborts the interpreter at its shutdown,
    after every test has passed; waiting here also keeps one test's worker from
    running on into the next.
    """
    yield
    from qtpy.QtCore import QThreadPool

    assert QThreadPool.globalInstance().waitForDone(60_000), "a worker ran on for 60 s"


@pytest.fixture(scope="session")
def demo():
    """The engine's demo tensile test (rendered once: it takes a couple of seconds)."""
    return demo_sequence()


@pytest.fixture(scope="session")
def short_demo():
    """The demo test cut to 7 frames (0 to 4 % strain), to keep tracking tests short."""
    return demo_sequence(n_frames=7)


@pytest.fixture(scope="session")
def demo_folder(demo, tmp_path_factory) -> Path:
    """The demo frames as float32 TIFFs, so the reader returns exactly the demo arrays."""
    folder = tmp_path_factory.mktemp("demo_tiffs")
    for i, frame in enumerate(demo.frames):
        tifffile.imwrite(folder / f"IMG_{i + 1}.tif", np.asarray(frame, np.float32))
    return folder


@pytest.fixture
def demo_viewer(make_napari_viewer, demo):
    """A viewer holding the demo stack and its ROI corners, as the sample data gives them."""
    viewer = make_napari_viewer()
    viewer.open_sample("napari-paperstrain", "demo_tensile_test")
    return viewer


@pytest.fixture
def analysis_widget(demo_viewer):
    """The docked analysis widget on the demo viewer."""
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    widget = PaperStrainWidget(demo_viewer)
    demo_viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    return widget


@pytest.fixture
def tracking_widget(make_napari_viewer, short_demo):
    """The analysis widget on a viewer holding the 7-frame demo and its ROI corners."""
    from napari_paperstrain.gui import ROI_LAYER, roi_layer_kwargs
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    viewer = make_napari_viewer()
    viewer.add_image(np.stack(short_demo.frames), name="short demo", contrast_limits=[0, 1])
    viewer.add_points(short_demo.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    return widget
