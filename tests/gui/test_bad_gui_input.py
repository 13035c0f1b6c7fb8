"""Bad input in napari: one line saying what is wrong and what to do, and nothing run.

Invalid parameters on screen refuse Track and Save project (they must never run with the
older parameters the state still holds, nor raise); a frame file that cannot be read is
shown blank with one warning, while tracking and the preview still stop at it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import tifffile
from napari.utils.notifications import NotificationSeverity, notification_manager

from napari_paperstrain.engine import FrameError
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.gui import MAXIMA_LAYER, ROI_LAYER, LayerFrames, roi_layer_kwargs
from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

pytestmark = pytest.mark.gui

INVALID_DOT = (
    "Dot size (mm) 5 is not below Pitch (mm) 1; set the printed dot diameter, or auto (0) "
    "to estimate it"
)


@pytest.fixture
def notes() -> Iterator[list]:
    """The napari notifications (show_error, show_warning, ...) made during the test."""
    got: list = []
    notification_manager.notification_ready.connect(got.append)
    yield got
    notification_manager.notification_ready.disconnect(got.append)


def _messages(notes: list, severity: NotificationSeverity) -> list[str]:
    return [n.message for n in notes if n.severity == severity]


def _settled(widget: PaperStrainWidget, qtbot) -> None:
    qtbot.waitUntil(lambda: widget.state.first is not None, timeout=30000)
    qtbot.waitUntil(lambda: not widget.tune.busy, timeout=30000)


def test_track_refuses_invalid_parameters_on_screen(tracking_widget, notes, qtbot):
    w = tracking_widget
    _settled(w, qtbot)
    before = w.state.params
    assert w.tune.dot.value() < 1.0 == w.tune.pitch.value()
    del notes[:]
    w.tune.dot.setValue(5.0)  # larger than the 1 mm pitch
    w.tune.base_m.setValue(3)
    assert w.tune.busy  # clicked within the preview's debounce
    w.track.track_button.click()

    assert w.track.worker is None and w.state.analysis is None
    assert w.track.track_button.isEnabled()
    assert w.track.status.text() == f"cannot track: {INVALID_DOT}"
    assert w.tune.status.text() == INVALID_DOT
    assert [(n.severity, n.message) for n in notes] == [
        (NotificationSeverity.ERROR, f"cannot track: {INVALID_DOT}")
    ]
    # No preview either, and none shown of other values than those on screen.
    assert not w.tune.busy and w.state.first is None
    assert len(w.viewer.layers[MAXIMA_LAYER].data) == 0
    assert w.state.params == before  # older, and used by nothing
    qtbot.wait(300)  # the debounce is over: the preview does not say it a second time
    assert len(notes) == 1 and w.track.worker is None and w.state.analysis is None

    # Valid values, Track clicked at once again: the run uses exactly them.
    w.tune.dot.setValue(0.25)
    assert w.tune.busy
    with qtbot.waitSignal(w.state.analysis_changed, timeout=60000):
        assert w.track.start() is not None
    qtbot.waitUntil(lambda: w.track.worker is None, timeout=10000)
    used = w.state.analysis.params
    assert (used.dot_mm, used.base_m, used.pitch_mm) == (0.25, 3, 1.0)
    assert _messages(notes, NotificationSeverity.ERROR) == [f"cannot track: {INVALID_DOT}"]


def test_save_project_refuses_invalid_parameters(tracking_widget, notes, qtbot, tmp_path):
    w = tracking_widget
    _settled(w, qtbot)
    del notes[:]
    w.tune.dot.setValue(5.0)
    failed: list[str] = []
    w.project.failed.connect(failed.append)
    path = tmp_path / "project.json"

    assert w.project.save_to(path) is None
    assert w.project.worker is None and not path.exists()
    assert w.project.status.text() == f"cannot save the project: {INVALID_DOT}"
    assert failed == [f"cannot save the project: {INVALID_DOT}"]
    assert [(n.severity, n.message) for n in notes] == [
        (NotificationSeverity.ERROR, f"paperstrain: cannot save the project: {INVALID_DOT}")
    ]


def _bad_folder(frames: list[np.ndarray], folder: Path, bad: int) -> Path:
    folder.mkdir()
    for i, frame in enumerate(frames):
        tifffile.imwrite(folder / f"IMG_{i + 1}.tif", np.asarray(frame, np.float32))
    path = folder / f"IMG_{bad + 1}.tif"
    path.write_bytes(b"not a tiff" * 100)
    return path


def test_unreadable_starting_frame_is_shown_blank_not_analysed(
    make_napari_viewer, short_demo, notes, qtbot, tmp_path
):
    bad = len(short_demo.frames) // 2  # where napari's frame slider starts
    path = _bad_folder(short_demo.frames, tmp_path / "frames", bad)
    with pytest.raises(FrameError) as read:
        read_frame(path)
    reason = str(read.value)
    assert reason.startswith(f"{path.name}: not a readable image") and "\n" not in reason
    shown_blank = f"{reason} (frame {bad} is shown blank; tracking stops at it)"

    viewer = make_napari_viewer()
    (layer,) = viewer.open(path.parent, plugin="napari-paperstrain")  # no error
    assert viewer.dims.current_step[0] == bad
    assert [(n.severity, n.message) for n in notes] == [
        (NotificationSeverity.WARNING, shown_blank)
    ]
    # Shown: the placeholder on the bad frame, the frames themselves elsewhere.
    centre = (bad, *np.array(short_demo.frames[0].shape) // 2)
    assert layer.get_value(centre) == 0.0
    np.testing.assert_array_equal(np.asarray(layer.data[bad]), 0.0)
    viewer.dims.set_current_step(0, 0)
    assert layer.get_value((0, *centre[1:])) == short_demo.frames[0][centre[1:]]
    # The engine's frames are not the placeholder: they raise the reading error.
    with pytest.raises(FrameError, match=f"^{path.name}: not a readable image"):
        LayerFrames(layer.data)[bad]
    with pytest.raises(FrameError):
        layer.data[bad].compute()

    viewer.add_points(short_demo.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    _settled(widget, qtbot)
    viewer.dims.set_current_step(0, bad)  # the preview detects on the frame shown
    qtbot.waitUntil(lambda: widget.tune.status.text() == reason, timeout=30000)
    assert widget.track.start() is not None
    qtbot.waitUntil(lambda: widget.track.worker is None, timeout=60000)
    assert widget.track.status.text() == f"Tracking failed: {reason}"
    assert widget.state.analysis is None and widget.track.bar.value() == bad
    assert _messages(notes, NotificationSeverity.ERROR)[-1] == f"Tracking failed: {reason}"
    assert _messages(notes, NotificationSeverity.WARNING) == [shown_blank]  # warned once
    assert all("\n" not in n.message for n in notes)

    viewer.layers.remove(layer)  # a whole layer, so it goes without an error
    assert layer not in viewer.layers
