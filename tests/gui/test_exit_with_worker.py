"""Quitting napari while a preview still runs must end the process cleanly.

Before ``_widgets._workers.wait_at_exit`` the worker finished after Qt had deleted its
signals and PyQt aborted the interpreter (SIGABRT). The viewer runs in a child process,
since the abort happens at that process's exit; it inherits this test's X display.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SCRIPT = """
import napari
from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget

viewer = napari.Viewer(show=False)
viewer.open_sample("napari-paperstrain", "demo_tensile_test")
widget = PaperStrainWidget(viewer)
viewer.window.add_dock_widget(widget)
widget.tune.update_preview()
assert widget.tune.busy, "the preview should still be running"
viewer.close()
print("closed with the preview running")
"""


@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="needs an X display (xvfb-run)")
def test_quitting_while_a_preview_runs_exits_cleanly():
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300
    )
    assert "closed with the preview running" in done.stdout, done.stderr[-2000:]
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Aborted" not in done.stderr and "Traceback" not in done.stderr
