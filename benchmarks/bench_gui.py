"""Tracking from napari's button, the window's responsiveness, and a frame step after it.

Usage (needs a display: the viewer is shown, as a user would see it)::

    xvfb-run -a python benchmarks/bench_gui.py [--frames 21] [--repeat 2]

In one process, on the demo tensile test (the sample data's ROI):

* engine: ``workflow.drain(iter_run(...))`` on the widget's frames, ROI, parameters and
  corrections, on this thread, with no viewer work: what the button's run costs at best;
* button: from ``TrackWidget.start()`` to the results drawn (maps, markers, plots) and
  the event loop idle again;
* gap while tracking: the longest interval between two ticks of a 2 ms timer on the GUI
  thread while the worker runs;
* freeze on results: the longest tick interval from the worker's result to the results
  drawn;
* frame step: from ``dims.set_current_step`` to the canvas painted, median over the
  frames, with the analysis shown, against a bare viewer holding the same stack.

Budgets (issue 17): button within 1.3 x engine; no gap over 50 ms while tracking; no
freeze over 200 ms on results; a frame step within 1.5 x bare napari.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _bench_gui import painted, wait


class Ticks:
    """A 2 ms timer on the GUI thread recording when it fired."""

    def __init__(self) -> None:
        from qtpy.QtCore import QTimer

        self.times: list[float] = []
        self.timer = QTimer()
        self.timer.setInterval(2)
        self.timer.timeout.connect(lambda: self.times.append(time.perf_counter()))

    def start(self) -> None:
        self.times = [time.perf_counter()]
        self.timer.start()

    def stop(self) -> None:
        self.timer.stop()
        self.times.append(time.perf_counter())

    def max_gap(self, t0: float, t1: float) -> float:
        """The longest interval between ticks in [t0, t1] (edges included)."""
        ts = [t0, *[t for t in self.times if t0 < t < t1], t1]
        return float(np.max(np.diff(ts))) if len(ts) > 1 else 0.0


def _step_ms(viewer, n_frames: int) -> float:
    times = []
    for k in [*range(1, n_frames), *range(n_frames - 2, -1, -1)]:
        t = time.perf_counter()
        viewer.dims.set_current_step(0, k)
        painted(viewer)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=21)
    parser.add_argument("--repeat", type=int, default=2, help="tracking runs (best kept)")
    args = parser.parse_args()

    import napari

    from napari_paperstrain.engine.synth import demo_sequence
    from napari_paperstrain.gui import ROI_LAYER, roi_layer_kwargs
    from napari_paperstrain.gui._qt.analysis_widget import PaperStrainWidget
    from napari_paperstrain.workflow import drain, iter_run

    seq = demo_sequence(n_frames=args.frames)
    stack = np.stack(seq.frames)
    bare = napari.Viewer(show=True, title="bare")
    bare.add_image(stack, name="demo", contrast_limits=[0, 1])
    viewer = napari.Viewer(show=True, title="paperstrain")
    viewer.add_image(stack, name="demo", contrast_limits=[0, 1])
    viewer.add_points(seq.corners, name=ROI_LAYER, **roi_layer_kwargs())
    widget = PaperStrainWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Paper strain analysis")
    wait(lambda: widget.state.first is not None and not widget.tune.busy)
    state, track = widget.state, widget.track

    ticks = Ticks()
    best = None
    for _ in range(args.repeat):
        t = time.perf_counter()
        drain(iter_run(state.frames(), state.corners, state.params, corrections=state.corrections))
        engine = time.perf_counter() - t

        arrived: list[float] = []
        ticks.start()
        t0 = time.perf_counter()
        worker = track.start()
        worker.returned.connect(lambda *_, got=arrived: got.append(time.perf_counter()))
        wait(lambda: track.worker is None)
        painted(viewer)
        t1 = time.perf_counter()
        ticks.stop()
        run = {
            "engine": engine,
            "button": t1 - t0,
            "gap": ticks.max_gap(t0, arrived[0]),
            "freeze": ticks.max_gap(arrived[0], t1),
        }
        if best is None or run["button"] / run["engine"] < best["button"] / best["engine"]:
            best = run
        time.sleep(0.2)

    step = _step_ms(viewer, args.frames)
    step_bare = _step_ms(bare, args.frames)
    ratio = best["button"] / best["engine"]
    print(f"demo: {args.frames} frames, {seq.frames[0].shape[0]} x {seq.frames[0].shape[1]} px")
    print(
        f"tracking: engine {best['engine']:.2f} s, button {best['button']:.2f} s "
        f"({ratio:.2f} x, budget 1.3 x)"
    )
    print(f"longest event-loop gap while tracking: {1e3 * best['gap']:.0f} ms (budget 50 ms)")
    print(f"longest freeze when the results arrive: {1e3 * best['freeze']:.0f} ms (budget 200)")
    print(
        f"frame step: {step:.0f} ms with the results shown, {step_bare:.0f} ms in bare "
        f"napari ({step / step_bare:.2f} x, budget 1.5 x)"
    )
    viewer.close()
    bare.close()


if __name__ == "__main__":
    main()
