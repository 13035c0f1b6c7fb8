"""Helpers of the GUI benchmarks: peak memory, waiting for the canvas, a dot-grid frame.

Imported by ``bench_reader.py`` (a script run from any folder: Python puts the script's
folder, ``benchmarks``, on ``sys.path``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

__all__ = ["DOT_PX", "PITCH_PX", "dot_grid", "painted", "reset_hwm", "vm_hwm_bytes", "wait"]

PITCH_PX = 30  # dot grid of the generated frames: 1 mm pitch at 30 px/mm ...
DOT_PX = 9  # ... with 0.3 mm dots


def dot_grid(shape: tuple[int, int]) -> np.ndarray:
    """True on the dots of a frame of ``shape`` (dot centres at (k + 1/2) pitch)."""
    yy, xx = np.mgrid[:PITCH_PX, :PITCH_PX] - (PITCH_PX - 1) / 2
    reps = (-(-shape[0] // PITCH_PX), -(-shape[1] // PITCH_PX))
    return np.tile(np.hypot(yy, xx) <= DOT_PX / 2, reps)[: shape[0], : shape[1]]


def vm_hwm_bytes() -> int:
    """This process's peak RSS so far (``VmHWM``), in bytes."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status (Linux only)")


def reset_hwm() -> None:
    """Start the peak-RSS counter afresh (see :func:`vm_hwm_bytes`)."""
    # "5" resets the peak-RSS counter of this process (Linux >= 4.0).
    Path("/proc/self/clear_refs").write_text("5")


def wait(condition, timeout: float = 120.0) -> None:
    """Process Qt events until ``condition()`` is true (TimeoutError after ``timeout`` s)."""
    from qtpy.QtWidgets import QApplication

    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise TimeoutError("the viewer did not reach the expected state")
        QApplication.processEvents()
        time.sleep(0.002)


def painted(viewer) -> None:
    """Return once the canvas has painted the current state (a screenshot renders it)."""
    from qtpy.QtWidgets import QApplication

    QApplication.processEvents()
    viewer.screenshot(canvas_only=True, flash=False)
