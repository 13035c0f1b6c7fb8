"""Step 3: correct the frame-0 grid by editing its points; edits become ``Corrections``.

The "Grid (frame 0)" Points layer shows one point per node that has a dot, with the
node's ``grid_row`` and ``grid_col`` as features. The user edits it with napari's tools:

* a deleted point (a fibre or smudge taken for a dot) deletes its node;
* a moved point forces its node onto the dot it was dropped on (within half a pitch of
  the node), or is put back with the reason when no dot is there;
* an added point forces the nearest node that has no dot, on the dot it was put on.

A dropped or added point is moved onto the dot under it first (:func:`~.._snap.snap_to_dot`):
the engine's sub-pixel refinement reaches only about a dot radius, and a point left beside
its dot would be tracked onto the dot from frame 1 on, a false strain on every base it ends.

The corrections accumulate on the shared state and are used by every later preview and
tracking run, so they survive re-tracking with other parameters.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from napari.layers import Points
from napari.layers.base import ActionType
from napari.utils.notifications import show_error, show_warning
from qtpy.QtCore import QTimer
from qtpy.QtWidgets import QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from napari_paperstrain.engine.grid import Corrections, GridAssignment, dot_taken
from napari_paperstrain.engine.track import suspect_unplaced
from napari_paperstrain.gui._snap import SNAP_REACH, snap_to_dot
from napari_paperstrain.gui._state import (
    GRID_LAYER,
    ROLE_KEY,
    AnalysisState,
    same_layer,
    upsert_layer,
)

if TYPE_CHECKING:
    import napari

    from napari_paperstrain.engine import FirstFrame

__all__ = ["EMPTY_LAYER", "SUSPECT_LAYER", "CorrectWidget", "edits_to_corrections"]

EMPTY_LAYER = "Empty nodes (frame 0)"
#: Rings around the frame-0 dots a fibre probably crosses (engine ``suspect_unplaced``):
#: tracking cannot flag them, so the user is shown them where they can delete them.
SUSPECT_LAYER = "Suspect dots (frame 0)"
_MOVE_TOLERANCE_PX = 0.05  # below this a "move" is a click without a drag


def _bad_move(
    point: np.ndarray, node: tuple[int, int], assignment: GridAssignment, pitch_px: float
) -> str | None:
    """Why the point of ``node`` cannot be dropped at ``point``, or None if it can."""
    where = f"grid point ({node[0]}, {node[1]}) was dropped"
    taken = dot_taken(point, node, assignment, pitch_px)
    if taken is not None:
        # Two nodes on one dot: both would track it, and the strain between them is 0.
        return (
            f"{where} on the dot of grid point ({taken[0]}, {taken[1]}); drag it onto its "
            "own dot, or delete it"
        )
    offset = float(np.hypot(*(point - assignment.nodes[node])))
    if offset > 0.5 * pitch_px:
        # The engine refuses it too: a dot that far from its node belongs to no node.
        return (
            f"{where} {offset:.1f} px from its node, more than half a pitch "
            f"({0.5 * pitch_px:.1f} px); drag it onto its own dot, or delete it"
        )
    return None


def _moved_to(
    p: np.ndarray,
    node: tuple[int, int],
    assignment: GridAssignment,
    pitch_px: float,
    snap: Callable[[np.ndarray], np.ndarray | None] | None,
) -> tuple[np.ndarray | None, str | None]:
    """Where the point of ``node``, found at ``p``, forces it: (None, None) for nowhere
    new (left on its dot, or dragged back onto it), (None, why) for a refused drop."""
    valid, pos = assignment.valid, assignment.positions
    if valid[node] and np.hypot(*(p - pos[node])) <= _MOVE_TOLERANCE_PX:
        return None, None
    if snap is not None:
        on_dot = snap(p)
        if on_dot is None:
            return None, (
                f"grid point ({node[0]}, {node[1]}) was dropped where no dot is within "
                f"{SNAP_REACH * pitch_px:.1f} px; drag it onto its dot, or delete it"
            )
        p = on_dot
        if valid[node] and np.hypot(*(p - pos[node])) <= _MOVE_TOLERANCE_PX:
            return None, None  # back on the dot it had
    problem = _bad_move(p, node, assignment, pitch_px)
    return (None, problem) if problem else (p, None)


def _added_to(
    p: np.ndarray, present: set[tuple[int, int]], assignment: GridAssignment, pitch_px: float
) -> tuple[tuple[int, int], str | None]:
    """The empty node an added point at ``p`` forces, or why it forces none."""
    n_rows, n_cols = assignment.valid.shape
    nodes = assignment.nodes.reshape(-1, 2)
    free = np.array([(r, c) not in present for r, c in np.ndindex(n_rows, n_cols)])
    dist = np.where(free, np.hypot(*(nodes - p).T), np.inf)
    k = int(np.argmin(dist))
    node = (k // n_cols, k % n_cols)
    if not dist[k] <= 0.5 * pitch_px:
        return node, (
            f"the added point at (row {p[0]:.1f}, col {p[1]:.1f}) is not within half a "
            "pitch of an empty grid node; add points only on missing dots inside the ROI"
        )
    taken = dot_taken(p, node, assignment, pitch_px)
    if taken is not None:
        return node, (
            f"the added point at (row {p[0]:.1f}, col {p[1]:.1f}) is on the dot of grid "
            f"point ({taken[0]}, {taken[1]}); add points only on missing dots"
        )
    return node, None


def edits_to_corrections(
    assignment: GridAssignment,
    points: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    previous: Corrections,
    pitch_px: float,
    snap: Callable[[np.ndarray], np.ndarray | None] | None = None,
) -> tuple[Corrections, list[str]]:
    """Translate the edited grid points into corrections, on top of ``previous``.

    Parameters
    ----------
    assignment : GridAssignment
        The frame-0 grid the points were drawn from.
    points : ndarray (K, 2)
        The layer's points (row, col) after editing.
    rows, cols : ndarray (K,) of int
        Their node, -1 for points the user added.
    previous : Corrections
        The corrections the assignment already includes.
    pitch_px : float
        Grid pitch: an added point must lie within half of it from an empty node.
    snap : callable, optional
        ``snap(point)`` gives the centre of the dot under a moved or added point, or None
        where there is none (a moved point is then refused; an added one kept as
        placed, for the engine to refine). None: points are taken as placed.

    Returns
    -------
    corrections : Corrections
    problems : list of str
        One line per added point that could not be given a node, and per point dragged
        onto no dot, onto another node's dot or beyond half a pitch from its node (left
        where it was).
    """
    deleted = dict.fromkeys(previous.deleted)
    forced = {(r, c): (y, x) for r, c, y, x in previous.forced}
    valid = assignment.valid
    n_rows, n_cols = valid.shape
    present: set[tuple[int, int]] = set()
    added = []
    problems: list[str] = []
    for p, r, c in zip(np.asarray(points, float), rows, cols, strict=True):
        node = (int(r), int(c))
        if not (0 <= node[0] < n_rows and 0 <= node[1] < n_cols) or node in present:
            added.append(p)
            continue
        present.add(node)
        p, problem = _moved_to(p, node, assignment, pitch_px, snap)
        if problem:
            problems.append(problem)
        if p is None:
            continue
        forced[node] = (float(p[0]), float(p[1]))
        deleted.pop(node, None)
    for node in map(tuple, np.argwhere(valid)):
        node = (int(node[0]), int(node[1]))
        if node not in present:
            deleted[node] = None
            forced.pop(node, None)
    for p in added:
        if snap is not None:
            on_dot = snap(p)
            p = p if on_dot is None else on_dot
        node, problem = _added_to(p, present, assignment, pitch_px)
        if problem:
            problems.append(problem)
            continue
        present.add(node)
        forced[node] = (float(p[0]), float(p[1]))
        deleted.pop(node, None)
    corrections = Corrections(
        deleted=tuple(sorted(deleted)),
        forced=tuple((r, c, y, x) for (r, c), (y, x) in sorted(forced.items())),
    )
    return corrections, problems


class CorrectWidget(QWidget):
    """Draws the editable frame-0 grid and turns the user's edits into corrections.

    Parameters
    ----------
    viewer : napari.viewer.Viewer
    state : AnalysisState
    frame0 : callable, optional
        ``frame0()`` gives the first frame, for snapping points onto its dots (default:
        read from the state's frames; the preview's cache holds it already).
    """

    def __init__(
        self,
        viewer: napari.viewer.Viewer,
        state: AnalysisState,
        frame0: Callable[[], np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        self.viewer = viewer
        self.state = state
        self._frame0 = frame0 if frame0 is not None else lambda: state.frames()[0]
        self._drawing = False
        self._layer: Points | None = None

        self.edit_button = QPushButton("Edit grid")
        self.edit_button.setToolTip(
            "Frame 0: delete a point on a fibre, add a missed dot, or drag a point onto its dot"
        )
        self.reset_button = QPushButton("Reset corrections")
        self.status = QLabel("No corrections.")
        self.status.setWordWrap(True)
        row = QHBoxLayout()
        row.addWidget(self.edit_button)
        row.addWidget(self.reset_button)
        layout = QVBoxLayout(self)
        layout.addLayout(row)
        layout.addWidget(self.status)

        self.edit_button.clicked.connect(self.start_editing)
        self.reset_button.clicked.connect(lambda: self.state.set_corrections(Corrections()))
        state.first_changed.connect(self.draw)
        state.corrections_changed.connect(self._show_count)
        state.corrections_dropped.connect(self._dropped)

    def grid_layer(self) -> Points | None:
        """The editable grid layer, once a preview has drawn it."""
        if self._layer is not None and self._layer in self.viewer.layers:
            return self._layer
        return None

    def start_editing(self) -> None:
        """Select the grid layer on frame 0, ready for deleting, adding and dragging."""
        layer = self.grid_layer()
        if layer is None:
            show_error("no grid to edit yet; set the ROI and let the preview run")
            return
        if self.state.frame_ndim == 3:
            step = list(self.viewer.dims.current_step)
            step[len(step) - 3] = 0
            self.viewer.dims.current_step = tuple(step)
        self.viewer.layers.selection.active = layer
        layer.mode = "select"

    def draw(self, first: FirstFrame | None) -> None:
        """Redraw the grid and empty-node layers from a new frame-0 assignment."""
        ndim = self.state.frame_ndim
        if first is None:
            for name in (GRID_LAYER, EMPTY_LAYER, SUSPECT_LAYER):
                if name in self.viewer.layers:
                    self.viewer.layers[name].data = np.empty((0, ndim))
            return
        a = first.assignment
        rc = np.argwhere(a.valid)
        forced = {(r, c) for r, c, _, _ in self.state.corrections.forced}
        features = pd.DataFrame(
            {
                "grid_row": rc[:, 0],
                "grid_col": rc[:, 1],
                # bool even when empty: a float column (every node deleted) makes napari's
                # colour cycle look up NaN.
                "forced": np.array([(int(r), int(c)) in forced for r, c in rc], bool),
            }
        )
        empty = a.nodes[~a.valid]
        suspect = a.positions[suspect_unplaced(first.asymmetry, a.valid, forced)]
        pts = a.positions[a.valid]
        if ndim == 3:
            on_frame_0 = (np.column_stack([np.zeros(len(q)), q]) for q in (pts, empty, suspect))
            pts, empty, suspect = on_frame_0
        size = 0.45 * first.pitch_px
        self._drawing = True
        try:
            layer = upsert_layer(
                self.viewer,
                GRID_LAYER,
                "points",
                pts.reshape(-1, ndim),
                ndim=ndim,
                features=features,
                size=size,
                face_color="transparent",
                border_color="forced",
                border_color_cycle=["lime", "orange"],
                border_width=0.2,
                metadata={ROLE_KEY: "grid"},
                refresh=("border_color",),
            )
            # New points are the user's additions: no node yet.
            layer.feature_defaults = {"grid_row": -1, "grid_col": -1, "forced": True}
            upsert_layer(
                self.viewer,
                EMPTY_LAYER,
                "points",
                empty.reshape(-1, ndim),
                ndim=ndim,
                size=0.4 * size,
                symbol="x",
                face_color="red",
                border_width=0,
                metadata={ROLE_KEY: "empty"},
            )
            upsert_layer(
                self.viewer,
                SUSPECT_LAYER,
                "points",
                suspect.reshape(-1, ndim),
                ndim=ndim,
                size=1.6 * size,
                face_color="transparent",
                border_color="magenta",
                border_width=0.12,
                metadata={ROLE_KEY: "suspect"},
            )
        finally:
            self._drawing = False
        if not same_layer(layer, self._layer):
            if self._layer is not None:
                self._layer.events.data.disconnect(self._on_edit)
            layer.events.data.connect(self._on_edit)
            self._layer = layer

    def _on_edit(self, event) -> None:
        action = getattr(event, "action", None)
        if self._drawing or action not in (
            ActionType.ADDED,
            ActionType.REMOVED,
            ActionType.CHANGED,
        ):
            return
        self.apply_edits()

    def apply_edits(self) -> Corrections:
        """Compare the grid layer with the assignment and update the shared corrections.

        Returns
        -------
        Corrections
            The corrections now on the state.
        """
        first, layer = self.state.first, self.grid_layer()
        if first is None or layer is None:
            return self.state.corrections
        feats = layer.features
        frame0 = self._frame0()
        pitch_mm = self.state.params.pitch_mm

        def snap(point: np.ndarray) -> np.ndarray | None:
            return snap_to_dot(
                frame0,
                point,
                res_px_per_mm=first.res_px_per_mm,
                dot_mm=first.dot_mm,
                pitch_mm=pitch_mm,
            )

        corrections, problems = edits_to_corrections(
            first.assignment,
            layer.data[:, -2:],
            feats["grid_row"].to_numpy(int),
            feats["grid_col"].to_numpy(int),
            self.state.corrections,
            first.pitch_px,
            snap=snap,
        )
        for message in problems:
            show_error(message)
        if corrections != self.state.corrections:
            self.state.set_corrections(corrections)  # the preview redraws the grid
        else:
            # Nothing changed (a point refused, or snapped back onto the dot it had): put
            # the points where the grid has them, after napari's own handler.
            QTimer.singleShot(0, lambda: self.draw(self.state.first))
        return self.state.corrections

    def _show_count(self, corrections: Corrections) -> None:
        if corrections.is_empty():
            self.status.setText("No corrections.")
        else:
            self.status.setText(
                f"Corrections: {len(corrections.deleted)} node(s) deleted, "
                f"{len(corrections.forced)} placed by hand (kept for every re-run)."
            )

    def _dropped(self, reason: str) -> None:
        message = f"paperstrain: {reason}"
        self.status.setText(message)
        show_warning(message)
