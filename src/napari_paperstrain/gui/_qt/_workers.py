"""Workers still running when Python exits: waited for, so that quitting never aborts.

Every widget runs its slow work (preview, tracking, project files, plates) in napari's
``thread_worker``, on Qt's global thread pool. Closing the viewer mid-preview and quitting
would otherwise leave a worker thread that finishes after Qt has deleted its signals'
object: its "returned" signal then raises in the worker thread and PyQt aborts the whole
process. :func:`wait_at_exit` registers, once, an ``atexit`` handler that lets the running
workers finish first; their results go nowhere (the widgets are gone), and a project being
saved is written whole (saves are atomic anyway).
"""

from __future__ import annotations

import atexit

from qtpy.QtCore import QThreadPool

__all__ = ["wait_at_exit"]

#: How long an exiting process waits for running workers, ms: a preview or one tracked
#: frame of a 26 MP RAW file takes a few seconds at most.
EXIT_WAIT_MS = 30_000
_registered = False


def _wait() -> None:
    QThreadPool.globalInstance().waitForDone(EXIT_WAIT_MS)


def wait_at_exit() -> None:
    """Make the interpreter's exit wait for running workers (registered once)."""
    global _registered
    if not _registered:
        atexit.register(_wait)
        _registered = True
