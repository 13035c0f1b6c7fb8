"""The user's corrections of the first-frame grid: nodes deleted, nodes placed by hand.

In napari they come from edits of the frame-0 grid (``_widgets/correct.py``); in a
project file from its ``corrections`` section. :func:`apply_corrections` puts them on an
assignment (:func:`~.grid.assign_grid`, :func:`~.geometry.assign_projective`), refusing
any that cannot be right: a node outside the grid, a forced position more than half a
pitch from its node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Corrections", "apply_corrections"]


@dataclass(frozen=True)
class Corrections:
    """The user's manual corrections of the first-frame grid.

    Attributes
    ----------
    deleted : tuple of (grid_row, grid_col)
        Nodes whose detected dot is wrong (a fibre, a smudge): never tracked.
    forced : tuple of (grid_row, grid_col, y_px, x_px)
        Nodes whose dot the user placed by hand (a missed dot, or one moved onto the
        right dot); refinement starts from the given point.
    """

    deleted: tuple[tuple[int, int], ...] = ()
    forced: tuple[tuple[int, int, float, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "deleted", tuple((int(r), int(c)) for r, c in self.deleted))
        object.__setattr__(
            self,
            "forced",
            tuple((int(r), int(c), float(y), float(x)) for r, c, y, x in self.forced),
        )
        # One correction per node: two would leave which one counts to the order of a list.
        seen: dict[tuple[int, int], str] = {}
        entries = [((r, c), "deleted") for r, c in self.deleted]
        entries += [((r, c), "forced") for r, c, _, _ in self.forced]
        for node, kind in entries:
            if node in seen:
                both = f"{kind} twice" if seen[node] == kind else f"{seen[node]} and {kind}"
                raise ValueError(
                    f"node (grid_row {node[0]}, grid_col {node[1]}) is {both} in the "
                    "corrections; keep one correction per node"
                )
            seen[node] = kind

    def is_empty(self) -> bool:
        """Whether no node is deleted or forced.

        Returns
        -------
        bool
            True when the corrections change nothing.
        """
        return not self.deleted and not self.forced


def apply_corrections(
    grid: np.ndarray,
    corrections: Corrections | None,
    forced_positions: np.ndarray | None = None,
    nodes: np.ndarray | None = None,
    pitch_px: float | None = None,
) -> np.ndarray:
    """Empty the deleted nodes of ``grid`` and put the forced ones in place, in place.

    Parameters
    ----------
    grid : ndarray of shape (R, C, 2)
        Dot centre per node (NaN: none), changed in place.
    corrections : Corrections or None
        Deleted nodes are set to NaN, forced nodes take their positions; None changes
        nothing.
    forced_positions : ndarray of shape (len(corrections.forced), 2), optional
        The refined (row, col) px of the forced nodes, in the order of
        ``corrections.forced``; their clicks when omitted.
    nodes, pitch_px : ndarray of shape (R, C, 2) and float, optional
        The theoretical nodes and the pitch: given both, a forced position farther than
        half a pitch from its node is refused, as a detected dot that far would be.

    Returns
    -------
    ndarray of shape (R, C, 2)
        ``grid``.

    Raises
    ------
    ValueError
        A deleted or forced node outside the grid: the corrections were made on another
        grid (another ROI or pitch), and applying the others would mark the wrong dots.
        Or a forced position off its node by more than half a pitch: it is another
        node's dot, or none.
    """
    corrections = corrections or Corrections()
    n_rows, n_cols = grid.shape[:2]
    corrected = [("deleted", r, c) for r, c in corrections.deleted]
    corrected += [("forced", r, c) for r, c, _, _ in corrections.forced]
    for kind, r, c in corrected:
        if not (0 <= r < n_rows and 0 <= c < n_cols):
            raise ValueError(
                f"{kind} node (grid_row {r}, grid_col {c}) is outside the grid of {n_rows} x "
                f"{n_cols} nodes (grid_row 0 to {n_rows - 1}, grid_col 0 to {n_cols - 1}): "
                "the corrections were made on another grid; remove it from the corrections "
                "or reset them"
            )
    for r, c in corrections.deleted:
        grid[r, c] = np.nan
    if corrections.forced:
        clicks = [(y, x) for _, _, y, x in corrections.forced]
        points = np.asarray(forced_positions if forced_positions is not None else clicks, float)
        for (r, c, _, _), point in zip(corrections.forced, points, strict=True):
            if nodes is not None and pitch_px is not None:
                _check_forced_near_node((r, c), point, nodes[r, c], pitch_px)
            grid[r, c] = point
    return grid


def _check_forced_near_node(
    node: tuple[int, int], point: np.ndarray, predicted: np.ndarray, pitch_px: float
) -> None:
    offset = float(np.hypot(*(np.asarray(point, float) - predicted)))
    if offset > 0.5 * pitch_px:
        r, c = node
        raise ValueError(
            f"forced node (grid_row {r}, grid_col {c}) at (row {point[0]:.1f}, col "
            f"{point[1]:.1f}) is {offset:.1f} px from where that node lies (row "
            f"{predicted[0]:.1f}, col {predicted[1]:.1f}), more than half a pitch "
            f"({0.5 * pitch_px:.1f} px); move it onto that node's dot, or remove it from "
            "the corrections"
        )
