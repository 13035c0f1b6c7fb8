"""What the steps of the analysis share: the frames, ROI, parameters, corrections, results.

Kept free of Qt so that the sample-data hook can import the layer names and styles. The
steps talk through the signals of :class:`AnalysisState` rather than through each other,
so each widget module can be read (and tested) on its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from psygnal import Signal

from napari_paperstrain.engine import Parameters
from napari_paperstrain.engine.grid import Corrections, order_corners

if TYPE_CHECKING:
    import napari
    from napari.layers import Image, Layer

    from napari_paperstrain.engine import Analysis, FirstFrame
    from napari_paperstrain.engine.rig import RigResult
    from napari_paperstrain.workflow import RigOptions

__all__ = [
    "GRID_LAYER",
    "MAXIMA_LAYER",
    "RESULT_ROLES",
    "ROI_LAYER",
    "ROI_SHAPE_LAYER",
    "ROLE_KEY",
    "TRACKED_LAYER",
    "TRACKS_LAYER",
    "AnalysisState",
    "LayerFrames",
    "RunInputs",
    "layer_key",
    "remove_result_layers",
    "roi_layer_kwargs",
    "same_layer",
    "upsert_layer",
]

ROI_LAYER = "ROI corners"
ROI_SHAPE_LAYER = "ROI"
MAXIMA_LAYER = "Maxima (preview)"
GRID_LAYER = "Grid (frame 0)"
TRACKED_LAYER = "Tracked markers"
TRACKS_LAYER = "Tracks"
#: Roles of the layers showing an analysis' results (removed when there is none).
RESULT_ROLES = ("strain", "markers", "tracks")
#: Layer metadata key marking the layers this plugin made (never analysed as frames).
ROLE_KEY = "paperstrain_role"


#: Axis names of the plugin's layers, right-aligned as napari aligns layers: a frame
#: stack is (frame, row, col), a frame-0 annotation (row, col). napari names the viewer's
#: axes after them, so the slider reads "frame".
AXIS_LABELS = ("frame", "row", "col")


def axis_labels(ndim: int) -> tuple[str, ...]:
    """The last ``ndim`` of :data:`AXIS_LABELS`."""
    return AXIS_LABELS[-ndim:]


def roi_layer_kwargs() -> dict[str, Any]:
    """Style of the "ROI corners" Points layer (also used by the sample data)."""
    return {
        "axis_labels": axis_labels(2),
        "face_color": "transparent",
        "border_color": "yellow",
        "border_width": 0.15,
        "size": 14,
        "symbol": "disc",
        "metadata": {ROLE_KEY: "roi"},
    }


class LayerFrames(Sequence):
    """An image layer's data as the engine's sequence of 2-D float32 frames.

    Indexing a dask stack computes one frame only, so the tracker (in its worker thread)
    reads the files one at a time exactly as the CLI does.

    Parameters
    ----------
    data : array-like of shape (F, M, N) or (M, N)
        numpy or dask; a 2-D image is a one-frame sequence.
    """

    def __init__(self, data: Any) -> None:
        self._data = data
        self._single = getattr(data, "ndim", 0) == 2

    def __len__(self) -> int:
        return 1 if self._single else int(self._data.shape[0])

    def __getitem__(self, index: int) -> np.ndarray:  # type: ignore[override]
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range for {len(self)} frames")
        frame = self._data if self._single else self._data[index]
        if hasattr(frame, "compute"):
            frame = frame.compute()
        return np.asarray(frame, dtype=np.float32)


def remove_result_layers(viewer: napari.viewer.Viewer) -> None:
    """Remove the layers showing an analysis' results (strain maps, markers, tracks)."""
    for layer in [x for x in viewer.layers if x.metadata.get(ROLE_KEY) in RESULT_ROLES]:
        viewer.layers.remove(layer)


def _same_dots(a: np.ndarray, b: np.ndarray, tolerance_px: float) -> bool:
    """Whether two sets of four ROI corners click the same dots (in any order)."""
    a, b = order_corners(np.asarray(a, float)), order_corners(np.asarray(b, float))
    return bool(np.all(np.hypot(*(a - b).T) < tolerance_px))


def layer_key(layer: Layer | None) -> object | None:
    """A layer's identity: its ``unique_id`` (None for no layer).

    Not ``id()`` or ``is``: napari hands a widget opened from the Plugins menu a viewer
    whose every layer lookup returns a new proxy of the layer, so the same layer would
    never match itself.
    """
    return None if layer is None else layer.unique_id


def same_layer(a: Layer | None, b: Layer | None) -> bool:
    """Whether ``a`` and ``b`` are the same layer (or both None), proxied or not."""
    return layer_key(a) == layer_key(b)


@dataclass(frozen=True)
class RunInputs:
    """What a tracking run is computed from, to tell whether its results are still current.

    Attributes
    ----------
    image_id : object
        :func:`layer_key` of the image layer tracked.
    corners : tuple of (row, col), or None
    params : Parameters
    corrections : Corrections
    """

    image_id: object
    corners: tuple[tuple[float, float], ...] | None
    params: Parameters
    corrections: Corrections


class AnalysisState:
    """The analysis being built in one viewer, and signals when any part of it changes.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    """

    image_changed = Signal(object)
    corners_changed = Signal(object)
    params_changed = Signal(object)
    first_changed = Signal(object)
    corrections_changed = Signal(object)
    #: Why the manual corrections were dropped (one line): the grid they name is gone.
    corrections_dropped = Signal(str)
    analysis_changed = Signal(object)

    def __init__(self, viewer: napari.viewer.Viewer) -> None:
        self.viewer = viewer
        self.image_layer: Image | None = None
        self.corners: np.ndarray | None = None
        self.params = Parameters()
        self.first: FirstFrame | None = None
        self.corrections = Corrections()
        #: The image (layer_key) and ROI corners the corrections were made on.
        self._corrections_grid: tuple[object, np.ndarray | None] | None = None
        self.analysis: Analysis | None = None
        #: The inputs of :attr:`analysis` (None without one): a project saves its results
        #: only while they still are the inputs on screen.
        self.analysis_inputs: RunInputs | None = None
        self._run_inputs: RunInputs | None = None
        #: The analysis as tracked, before any plates were applied (None when unknown:
        #: restored from a project's results). Plates are applied to it, never twice.
        self.tracked: Analysis | None = None
        #: The plates result applied to :attr:`analysis` and the options it came from
        #: (both None: none applied; only ``rig`` None: restored from a project's results).
        self.rig: RigResult | None = None
        self.rig_options: RigOptions | None = None
        #: A plates result read back from an opened project's results, for the plots only:
        #: the plates were not applied here, so it is never saved again (None otherwise).
        self.restored_rig: RigResult | None = None
        #: The plates followed while :attr:`tracked` was tracked (``_plate_pass``), for
        #: the plates step to reuse instead of reading the frames again (None: none).
        self.plate_pass = None

    @property
    def shown_rig(self) -> RigResult | None:
        """The plates result the plots show: :attr:`rig`, else :attr:`restored_rig`."""
        return self.rig if self.rig is not None else self.restored_rig

    def inputs(self) -> RunInputs:
        """The image, corners, parameters and corrections as they are now."""
        corners = None if self.corners is None else tuple(map(tuple, self.corners.tolist()))
        return RunInputs(layer_key(self.image_layer), corners, self.params, self.corrections)

    def begin_run(self, inputs: RunInputs | None = None) -> None:
        """Note the inputs of the analysis to come: the next :meth:`set_analysis` gets them.

        Parameters
        ----------
        inputs : RunInputs, optional
            Default :meth:`inputs`; a restored analysis gives those it was computed from.
        """
        self._run_inputs = inputs if inputs is not None else self.inputs()

    def run_frames_shown(self) -> bool:
        """Whether the frames of the run begun (:meth:`begin_run`) are still those chosen
        (True when no run was begun: nothing to compare)."""
        run = self._run_inputs
        return run is None or run.image_id == layer_key(self.image_layer)

    def analysis_is_current(self) -> bool:
        """Whether there is an analysis and its inputs are still those on screen."""
        return self.analysis is not None and self.analysis_inputs == self.inputs()

    def frames(self) -> LayerFrames:
        """The frames of the chosen image layer."""
        if self.image_layer is None:
            raise ValueError("no image layer chosen; open a frame sequence first")
        return LayerFrames(self.image_layer.data)

    @property
    def frame_ndim(self) -> int:
        """Data dimensions of the image layer: 3 for a stack, 2 for a single frame."""
        return 3 if self.image_layer is not None and self.image_layer.data.ndim == 3 else 2

    def current_frame(self) -> int:
        """The frame the viewer shows (0 for a single image)."""
        if self.frame_ndim == 2:
            return 0
        step = self.viewer.dims.current_step
        n = len(self.frames())
        return int(np.clip(step[len(step) - 3], 0, n - 1))

    def set_image(self, layer: Image | None, *, quiet: bool = False) -> None:
        """The frames analysed; ``quiet``: their corrections go without a warning (the
        frames were removed, as when the viewer closes)."""
        if not same_layer(layer, self.image_layer):
            self.image_layer = layer
            self._drop_stale_corrections(quiet=quiet)
            self.image_changed.emit(layer)
            if self.analysis is not None:
                # Results of other frames would be drawn over these, and exported as theirs.
                self.set_analysis(None)

    def set_corners(self, corners: np.ndarray | None) -> None:
        self.corners = corners
        self._drop_stale_corrections()
        self.corners_changed.emit(corners)

    def set_params(self, params: Parameters) -> None:
        if params != self.params:
            self.params = params
            self.params_changed.emit(params)

    def set_first(self, first: FirstFrame | None) -> None:
        self.first = first
        self.first_changed.emit(first)

    def set_corrections(self, corrections: Corrections, corners: np.ndarray | None = None) -> None:
        """The manual corrections, made on the grid of ``corners`` (default: the ROI now)."""
        basis = self.corners if corners is None else np.asarray(corners, float)
        self._corrections_grid = (layer_key(self.image_layer), basis)
        if corrections != self.corrections:
            self.corrections = corrections
            self.corrections_changed.emit(corrections)

    def _drop_stale_corrections(self, *, quiet: bool = False) -> None:
        """Drop the corrections once their grid is gone: other frames, or an ROI on other dots.

        They name grid nodes by (row, col): on another grid they would delete or move
        other dots, silently.
        """
        if self.corrections.is_empty() or self._corrections_grid is None:
            return
        image, basis = self._corrections_grid
        if image != layer_key(self.image_layer):
            reason = "the frames changed"
        elif self.corners is None or basis is None:
            return  # the ROI is being picked again: judged once it has four corners
        elif not _same_dots(basis, self.corners, self._half_pitch_px()):
            reason = "the ROI corners moved to other dots"
        else:
            return
        c = self.corrections
        n = len(c.deleted) + len(c.forced)
        what = "1 manual correction" if n == 1 else f"{n} manual corrections"
        self.corrections, self._corrections_grid = Corrections(), None
        self.corrections_changed.emit(self.corrections)
        if quiet:
            return
        self.corrections_dropped.emit(
            f"{reason}: dropped the {what} made on the old grid (corrections name grid "
            "nodes, which now lie on other dots); correct the new grid again"
        )

    def _half_pitch_px(self) -> float:
        if self.first is None:
            return 1.0  # no grid seen yet: any real move is another grid
        return 0.5 * self.first.res_px_per_mm * self.params.pitch_mm

    def set_analysis(self, analysis: Analysis | None) -> None:
        """A tracked analysis (or None), with no plates applied."""
        self._set_analysis(analysis, analysis, None, None)

    def set_rig(
        self,
        analysis: Analysis,
        rig: RigResult | None,
        options: RigOptions,
        tracked: Analysis | None,
        restored: RigResult | None = None,
    ) -> None:
        """An analysis with the plates of ``options`` applied to ``tracked``.

        ``rig`` None (and ``tracked`` None): restored from a project's current results,
        with ``restored`` the plates result read back from them for the plots.
        """
        self._set_analysis(analysis, tracked, rig, options, restored)

    def _set_analysis(self, analysis, tracked, rig, options, restored=None) -> None:
        self.analysis, self.tracked = analysis, tracked
        self.rig, self.rig_options = rig, options
        self.restored_rig = restored if rig is None else None
        self.analysis_inputs = self._run_inputs if analysis is not None else None
        self.analysis_changed.emit(analysis)


def upsert_layer(viewer: napari.viewer.Viewer, name: str, kind: str, data: Any, **kwargs):
    """Replace the data of layer ``name`` or add it, keeping the user's display settings.

    Replacing rather than re-adding keeps the layer's place in the list, its visibility and
    the user's opacity; ``kwargs`` are applied only when the layer is created, except
    ``features``, which must follow the data.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    name : str
    kind : {"points", "shapes", "image", "tracks"}
    data : array-like
    **kwargs
        Passed to ``viewer.add_<kind>`` on creation. Two are special: ``features`` is
        always applied, and ``refresh`` names further kwargs to re-apply on an update
        (e.g. per-point colours, which must follow a new number of points).

    Returns
    -------
    napari.layers.Layer
    """
    features = kwargs.pop("features", None)
    refresh = kwargs.pop("refresh", ())
    if name in viewer.layers:
        layer = viewer.layers[name]
        if kind == "shapes":
            layer.data = []
            if len(data):
                layer.add(data, shape_type=kwargs.get("shape_type", "polygon"))
        else:
            layer.data = data
        if features is not None:
            layer.features = features
        for attr in refresh:
            setattr(layer, attr, kwargs[attr])
        return layer
    add = getattr(viewer, f"add_{kind}")
    if features is not None:
        kwargs["features"] = features
    layer = add(data, name=name, **kwargs)
    layer.axis_labels = axis_labels(layer.ndim)
    return layer
