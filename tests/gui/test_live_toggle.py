"""The frames step's Live toggle: a folder written frame by frame while napari follows it."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from napari_paperstrain.gui._qt.live import LIVE_FRAMES, LIVE_MARKERS

pytestmark = [pytest.mark.gui, pytest.mark.slow]  # about 10 s: napari and 5 tracked frames


def test_live_toggle_grows_the_stack_and_keeps_the_run(make_napari_viewer, qtbot, demo, tmp_path):
    import tifffile

    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

    viewer = make_napari_viewer()
    widget = PaperStrainWidget(viewer)
    widget.state.corners = np.array(demo.corners)
    widget.state.params = widget.state.params.__class__(pitch_mm=1.0)
    live = widget.roi.live
    live.idle_timeout_s = 2.0
    folder = tmp_path / "camera"
    folder.mkdir()
    n = 5

    def camera() -> None:
        for i, frame in enumerate(demo.frames[:n]):
            tmp = folder / f"IMG_{i + 1}.tif.part"
            tifffile.imwrite(tmp, np.round(frame * 65535).astype(np.uint16))
            os.rename(tmp, folder / f"IMG_{i + 1}.tif")
            time.sleep(0.3)

    draws, finish = [], []  # how long the GUI thread spends drawing each frame, and at the end
    show, finished = live._show, live._finished

    def timed(record, slot):
        def run(item):
            t0 = time.perf_counter()
            slot(item)
            record.append(time.perf_counter() - t0)

        return run

    live._show, live._finished = timed(draws, show), timed(finish, finished)
    live.folder.setText(str(folder))
    thread = threading.Thread(target=camera, daemon=True)
    thread.start()
    stalls, last = [], time.perf_counter()
    live.check.setChecked(True)
    deadline = time.monotonic() + 90
    while live.result is None and time.monotonic() < deadline:
        qtbot.wait(20)  # the window keeps answering while frames are tracked
        now = time.perf_counter()
        stalls.append(now - last)
        last = now
    thread.join()
    assert live.result is not None, live.status.text()
    assert live.result.analysis.n_frames == n
    assert viewer.layers[LIVE_FRAMES].data.shape == (n, *demo.frames[0].shape)
    markers = viewer.layers[LIVE_MARKERS]
    assert len(markers.data) == 180 and (markers.data[:, 0] == n - 1).all()
    assert not live.check.isChecked() and "after 5 frames" in live.status.text()
    # The live run measures as the demo's truth: the last frame's Sy within 20 microstrain.
    sy = live.result.analysis.strain.mean_y[-1]
    # Frame 4 of the 21-frame demo: 4 / 20 of 4 %.
    assert abs(sy - 0.04 * (n - 1) / (len(demo.frames) - 1)) < 20e-6
    # No long freeze of the GUI thread (a draw per frame; measured: under 0.3 s).
    # One draw per frame, and the window answers while the frames are tracked. Measured
    # under Xvfb on a loaded machine: the first draw (adding the layers) 1.3 s, the later
    # ones 0.1 s; the longest stalls 1.9 s (that first draw) and 1.7 s while the first
    # frames are tracked in the worker; the run itself takes about 5 s.
    assert len(draws) == n and max(draws[1:]) < 1.0
    assert max(stalls) < 3.0
