"""Step 1's "Propose ROI": the four corner dots found with no clicks.

:func:`napari_paperstrain.engine.geometry.find_grid` runs on frame 0 in a
``thread_worker`` (about a second on a webcam frame, more on a 26-megapixel one), and the
largest complete grid rectangle's corners go into the "ROI corners" layer, where the user
accepts them or drags them as if clicked. The :class:`~.roi.RoiWidget` takes it with one
line at the end of its ``__init__``::

    add_propose_button(self)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from napari.qt.threading import FunctionWorker, thread_worker
from napari.utils.notifications import show_error
from qtpy.QtWidgets import QPushButton

from napari_paperstrain.engine.geometry import FoundGrid, find_grid

if TYPE_CHECKING:
    from napari_paperstrain.gui._qt.roi import RoiWidget

__all__ = ["add_propose_button", "propose_corners"]

PROPOSE_TEXT = "Propose ROI"


def propose_corners(widget: RoiWidget, button: QPushButton | None = None) -> FunctionWorker:
    """Find the grid on frame 0 in a worker and put its corners in the ROI layer.

    Parameters
    ----------
    widget : RoiWidget
        Its state's image layer gives frame 0; its "ROI corners" layer receives the
        corners (replacing any there), which redraws and publishes the ROI.
    button : QPushButton, optional
        Disabled while the search runs.

    Returns
    -------
    FunctionWorker
        Already started; ``returned`` carries the :class:`~..engine.geometry.FoundGrid`.

    Raises
    ------
    ValueError
        If no image layer is chosen.
    """
    frame0 = np.asarray(widget.state.frames()[0], dtype=np.float32)
    # Errors are reported by ``failed`` below, not re-raised in the event loop.
    worker = thread_worker(find_grid, start_thread=False, ignore_errors=True)(frame0)

    def done(found: FoundGrid) -> None:
        widget.roi_layer().data = found.corners  # emits the data event: the ROI redraws
        rows, cols = found.positions.shape[:2]
        widget.status.setText(
            f"Proposed: the largest complete grid, {rows} x {cols} dots "
            f"(pitch {found.pitch_px:.1f} px). Drag a corner to change it. " + widget.status.text()
        )

    def failed(exc: Exception) -> None:
        message = f"Propose ROI: {exc}"
        widget.status.setText(message)
        show_error(message)

    worker.returned.connect(done)
    worker.errored.connect(failed)
    if button is not None:
        button.setEnabled(False)
        worker.finished.connect(lambda: button.setEnabled(True))
    widget.status.setText("Looking for the grid on frame 0...")
    worker.start()
    return worker


def add_propose_button(widget: RoiWidget) -> QPushButton:
    """Add a "Propose ROI" button under the ROI widget's own buttons."""
    button = QPushButton(PROPOSE_TEXT)
    button.setToolTip("Find the grid on frame 0 and propose its 4 corner dots")

    def clicked() -> None:
        try:
            propose_corners(widget, button)
        except ValueError as exc:
            widget.status.setText(str(exc))
            show_error(str(exc))

    button.clicked.connect(clicked)
    widget.layout().addRow(button)
    return button
