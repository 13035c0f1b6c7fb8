"""Walk through the plugin on the demo sequence and save screenshots into docs/images/.

Run under a display, e.g. ``xvfb-run -a python scripts/screenshots.py``. Each step
drives the widgets through their public methods, waits for the GUI to settle and saves a
screenshot of the whole window (small palette PNGs, for the docs).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import napari
import numpy as np
from PIL import Image
from qtpy.QtWidgets import QApplication

OUT = Path(__file__).resolve().parents[1] / "docs" / "images"


def wait_until(condition: Callable[[], bool], timeout: float = 60.0) -> None:
    """Process Qt events until ``condition()`` holds (the widgets debounce and use threads)."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise TimeoutError("the GUI did not reach the expected state")
        QApplication.processEvents()
        time.sleep(0.02)


def settle(seconds: float = 0.5) -> None:
    """Let the canvas redraw (there is no signal for "painted")."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        QApplication.processEvents()
        time.sleep(0.02)


def shot(viewer: napari.Viewer, name: str, out: Path) -> Path:
    """Save the window as a 256-colour PNG (a fifth of the size of a true-colour one)."""
    settle()
    rgba = viewer.screenshot(canvas_only=False, flash=False)
    path = out / f"{name}.png"
    Image.fromarray(np.asarray(rgba)[..., :3]).quantize(256).save(path, optimize=True)
    print(f"{path.relative_to(out.parents[1])}: {path.stat().st_size // 1024} KiB")
    return path


def main(out: Path = OUT) -> None:
    out.mkdir(parents=True, exist_ok=True)
    viewer = napari.Viewer(show=True, title="napari-paperstrain demo")
    viewer.window.resize(1400, 1000)
    viewer.open_sample("napari-paperstrain", "demo_tensile_test")
    _, widget = viewer.window.add_plugin_dock_widget("napari-paperstrain", "Paper strain analysis")
    state = widget.state
    tune = widget.tune
    wait_until(lambda: state.first is not None and not tune.busy)
    viewer.layers.selection.active = viewer.layers["ROI corners"]
    shot(viewer, "01_roi_and_preview", out)

    # Tune: a low threshold shows why the automatic one matters (paper texture, fibres).
    # napari 0.9 moved the camera to viewer.scene; older versions have viewer.camera.
    camera = viewer.scene.camera if hasattr(viewer, "scene") else viewer.camera
    camera.zoom *= 2.2
    camera.center = (0, 120, 110)
    auto = tune.slider.value()
    tune.slider.setValue(auto // 4)
    wait_until(lambda: not tune.busy)  # the preview runs in a worker thread
    shot(viewer, "02_tune_low_threshold", out)
    tune.slider.setValue(auto)
    wait_until(lambda: not tune.busy)

    # Correct: delete the dot of node (4, 3) as if it sat on a fibre.
    widget.correct.start_editing()
    grid = widget.correct.grid_layer()
    feats = grid.features
    k = int(np.flatnonzero((feats["grid_row"] == 4) & (feats["grid_col"] == 3))[0])
    grid.selected_data = {k}
    grid.remove_selected()
    wait_until(lambda: not tune.busy and not state.first.assignment.valid[4, 3])
    shot(viewer, "03_correct_grid", out)

    # Track in the worker, then show the last frame with its eps_y map and the plots.
    viewer.reset_view()
    widget.track.start()
    wait_until(lambda: state.analysis is not None and widget.track.worker is None, 120)
    # The ROI and the previews belong to frame 0; the last frame shows the results only.
    for name in (
        "Maxima (preview)",
        "Grid (frame 0)",
        "Empty nodes (frame 0)",
        "ROI",
        "ROI corners",
    ):
        viewer.layers[name].visible = False
    viewer.layers.selection.active = viewer.layers["eps_y"]
    viewer.dims.set_current_step(0, len(state.analysis.positions) - 1)
    shot(viewer, "04_tracked_eps_y", out)
    widget.plots.save(out / "05_plots.png")
    print(f"docs/images/05_plots.png: {(out / '05_plots.png').stat().st_size // 1024} KiB")
    viewer.close()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="folder for the PNGs")
    main(parser.parse_args().out)
