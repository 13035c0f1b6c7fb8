"""Edit a saved project file in place: parameters, ROI, notes, grid corrections.

:func:`edit_project` is what ``paperstrain project set`` runs. Every change is checked
before anything is written, and the file is written atomically
(:func:`~._store.save_project`), so on any error it is left byte for byte as it was.

Grid corrections follow napari's rules (``gui/_qt/correct.py``): a node is named by its
(grid_row, grid_col) on the grid of the first frame; a node placed by hand must lie
within half a pitch of its node and not on another node's dot (within a quarter pitch,
:func:`~.engine.grid.dot_taken`); the engine then refines the placed point onto its dot
(:func:`~.engine.setup_first_frame`), keeping the point as given where it finds none, and
refuses a refined point more than half a pitch from its node, as for a project saved
from napari.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import TypeAdapter, ValidationError

from napari_paperstrain.engine import FirstFrame, Parameters, setup_first_frame
from napari_paperstrain.engine.grid import Corrections, GridAssignment, dot_taken
from napari_paperstrain.engine.io import read_frame
from napari_paperstrain.project._schema import FrameChangedWarning, Project, ProjectError
from napari_paperstrain.project._store import load_project, save_project

__all__ = [
    "CONTROL_DECIMALS",
    "PARAMETER_FIELDS",
    "EditReport",
    "edit_project",
    "estimate_parameters",
    "parameter_value",
    "set_parameters",
]

PathLike = str | os.PathLike[str]
Node = tuple[int, int]

#: The fields of the project file's ``parameters`` section (:class:`~.engine.Parameters`).
PARAMETER_FIELDS = tuple(f.name for f in dataclasses.fields(Parameters))
_PARAMETERS = TypeAdapter(Parameters)
#: Decimals of napari's parameter controls (``gui/_qt/tune.py`` builds them from this):
#: a project's value with more is shown rounded there, so its results would go stale.
CONTROL_DECIMALS = {
    "res_px_per_mm": 3,
    "pitch_mm": 3,
    "dot_mm": 3,
    "threshold": 5,
    "min_strain_fraction": 2,
}


@dataclass(frozen=True)
class EditReport:
    """What :func:`edit_project` did.

    Attributes
    ----------
    project : Project
        As saved.
    changed : tuple of str
        One line per part changed (parameters, ROI, notes, corrections).
    placed : tuple of str
        One line per node placed by hand: where it was given and where the engine found
        its dot (or that it kept the point as given).
    warnings : tuple of str
        Frames (or the machine log) changed since the project was saved.
    """

    project: Project
    changed: tuple[str, ...]
    placed: tuple[str, ...]
    warnings: tuple[str, ...]


def parameter_value(text: str) -> object:
    """A ``FIELD=VALUE`` value as JSON (numbers, true, false, null, lists), else a string.

    ``auto`` and ``none`` are null: the engine estimates the parameter.
    """
    if text.strip().lower() in ("auto", "none"):
        return None
    try:
        return json.loads(text)
    except ValueError:
        return text


def set_parameters(params: Parameters, values: Mapping[str, object]) -> Parameters:
    """``params`` with the fields of ``values`` replaced, checked as a project file's.

    Raises
    ------
    ProjectError
        An unknown field, a value of the wrong type (strict: no ``"2"`` for 2, no
        ``true`` for 1) or out of its range, named.
    """
    data = params.to_dict()
    for name, value in values.items():
        if name not in PARAMETER_FIELDS:
            raise ProjectError(
                f"parameter {name!r} does not exist; give one of {', '.join(PARAMETER_FIELDS)}"
            )
        data[name] = value
    try:
        # Through JSON, strictly: the very check a project file's parameters get on load.
        return _PARAMETERS.validate_json(json.dumps(data, allow_nan=False), strict=True)
    except ValueError as exc:  # ValidationError, or a NaN json.dumps refuses
        if not isinstance(exc, ValidationError):
            raise ProjectError(f"parameters: {exc}; give finite numbers") from None
        err = exc.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        if not err["loc"]:  # the engine's own range checks, which name the field
            raise ProjectError(msg) from None
        field = ".".join(str(k) for k in err["loc"])
        shown = json.dumps(values.get(str(err["loc"][0]), data.get(field)), default=str)
        raise ProjectError(
            f"parameter {field}={shown}: {msg}; give it as the project file holds it "
            "(paperstrain project show --json prints them)"
        ) from None


def estimate_parameters(
    image: np.ndarray,
    corners: np.ndarray,
    params: Parameters,
    corrections: Corrections | None = None,
    *,
    rounded: bool = False,
) -> Parameters:
    """``params`` with RES, dot size and threshold as the engine uses them on frame 0.

    What napari's preview does before it tracks ("Estimate from frame 0"): a project
    holding these values opens in napari with the very parameters it holds, where one
    holding None would be shown (and tracked) with the estimates. Note that a RES given
    scales the mm coordinates by itself, where None scales them by the grid's spacing
    (:func:`~.engine.measure`): the strains agree, the mm columns do not.

    With ``rounded``, the three are rounded as napari's controls show them
    (:data:`CONTROL_DECIMALS`), which is what napari then saves and tracks with.
    """
    first = setup_first_frame(image, corners, params, corrections)
    # The values used, given or estimated (a given value comes back as given).
    used = {"res_px_per_mm": first.res_px_per_mm, "dot_mm": first.dot_mm,
            "threshold": first.threshold}  # fmt: skip
    if rounded:  # as Qt's spin boxes round: the decimal text of the value, read back
        used = {k: float(f"{v:.{CONTROL_DECIMALS[k]}f}") for k, v in used.items()}
    return dataclasses.replace(params, **used)


def _frame0(project: Project) -> np.ndarray:
    # The route run_project and napari take for a project's frames.
    return read_frame(project.frame_paths()[0], "auto")


def _same_dots(a: FirstFrame, b: FirstFrame) -> bool:
    """Whether two first frames' grids start on the same dots (their snapped corners)."""
    half = 0.5 * min(a.pitch_px, b.pitch_px)
    same_shape = a.assignment.valid.shape == b.assignment.valid.shape
    return same_shape and bool(np.all(np.hypot(*(a.corners - b.corners).T) <= half))


def _check_node(node: Node, shape: tuple[int, int], what: str) -> None:
    rows, cols = shape
    if not (0 <= node[0] < rows and 0 <= node[1] < cols):
        raise ProjectError(
            f"{what} node {node[0]},{node[1]} is not on the grid of {rows} x {cols} nodes "
            f"(grid_row 0 to {rows - 1}, grid_col 0 to {cols - 1}, as in markers.csv); "
            "check the node, or the ROI"
        )


def _corrected(
    first: FirstFrame,
    base: Corrections,
    delete: Iterable[Node],
    place: Iterable[tuple[Node, tuple[float, float]]],
) -> Corrections:
    """``base`` with the nodes deleted and placed, by napari's rules; ProjectError if not."""
    a = first.assignment
    shape = a.valid.shape
    deleted = dict.fromkeys(base.deleted)
    forced = {(r, c): (y, x) for r, c, y, x in base.forced}
    valid, positions = a.valid.copy(), a.positions.copy()
    for node in delete:
        _check_node(node, shape, "deleted")
        if not valid[node] and node not in deleted:
            raise ProjectError(
                f"node {node[0]},{node[1]} has no dot in frame 0: there is nothing to delete; "
                "check the node (paperstrain project show lists the corrections)"
            )
        deleted[node] = None
        forced.pop(node, None)
        valid[node] = False
        positions[node] = np.nan
    pitch = first.pitch_px
    for node, point in place:
        _check_node(node, shape, "placed")
        if node in deleted and node not in base.deleted:
            raise ProjectError(
                f"node {node[0]},{node[1]} is both deleted and placed; give one of the two"
            )
        p = np.asarray(point, float)
        where = f"node {node[0]},{node[1]} placed at row {p[0]:.1f}, col {p[1]:.1f}"
        taken = dot_taken(p, node, GridAssignment(positions, valid, a.nodes), pitch)
        if taken is not None:
            raise ProjectError(
                f"{where} is on the dot of node {taken[0]},{taken[1]}; place it on its own "
                "dot, or delete it"
            )
        offset = float(np.hypot(*(p - a.nodes[node])))
        if offset > 0.5 * pitch:
            raise ProjectError(
                f"{where} is {offset:.1f} px from its node (row {a.nodes[node][0]:.1f}, col "
                f"{a.nodes[node][1]:.1f}), more than half a pitch ({0.5 * pitch:.1f} px); "
                "place it on its own dot, or delete it"
            )
        forced[node] = (float(p[0]), float(p[1]))
        deleted.pop(node, None)
        valid[node], positions[node] = True, p
    return Corrections(
        deleted=tuple(sorted(deleted)),
        forced=tuple((r, c, y, x) for (r, c), (y, x) in sorted(forced.items())),
    )


def _placed_lines(first: FirstFrame, place: Iterable[tuple[Node, tuple[float, float]]]) -> list:
    lines = []
    for (r, c), (y, x) in place:
        fy, fx = first.assignment.positions[r, c]
        if np.hypot(fy - y, fx - x) == 0:
            lines.append(
                f"node {r},{c} placed at row {y:.2f}, col {x:.2f}: no dot found there, kept "
                "as given"
            )
        else:
            lines.append(
                f"node {r},{c} placed at row {y:.2f}, col {x:.2f}: on its dot at row "
                f"{fy:.2f}, col {fx:.2f}"
            )
    return lines


def edit_project(
    path: PathLike,
    *,
    params: Mapping[str, object] | None = None,
    roi_corners: Iterable[tuple[float, float]] | None = None,
    notes: str | None = None,
    delete: Iterable[Node] = (),
    place: Iterable[tuple[Node, tuple[float, float]]] = (),
    reset_corrections: bool = False,
    estimate: bool = False,
) -> EditReport:
    """Change a saved project and write it back atomically; on any error leave it as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The project file.
    params : mapping of str to value, optional
        Parameters to replace by field name (:data:`PARAMETER_FIELDS`); None estimates
        the optional ones.
    roi_corners : array-like of shape (4, 2), optional
        New ROI corners (row, col). Corrections made on the old grid are kept only when
        the new corners lie on the same dots (else ProjectError: reset them).
    notes : str, optional
        New notes.
    delete : iterable of (grid_row, grid_col)
        Nodes whose dot is wrong (a fibre, a smudge): never tracked.
    place : iterable of ((grid_row, grid_col), (row, col))
        Nodes placed by hand on their dot, refined by the engine onto it.
    reset_corrections : bool
        Drop the corrections before applying ``delete`` and ``place``.
    estimate : bool
        Then fill in RES, dot size and threshold where None with the engine's estimates
        from the first frame, as napari does (:func:`estimate_parameters`).

    Returns
    -------
    EditReport

    Raises
    ------
    ProjectError
        The file cannot be read, a frame is missing, nothing to change, or a change that
        cannot be right (one line naming it).
    ValueError
        The first frame's setup refuses the edited project (an ROI off the dots, too few
        dots for the base, a placed dot refined beyond half a pitch).
    """
    delete, place = [tuple(map(int, n)) for n in delete], list(place)
    asked = params or roi_corners is not None or notes is not None or delete or place
    if not (asked or reset_corrections or estimate):
        raise ProjectError("nothing to change; give the parameters, ROI, notes or nodes to set")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FrameChangedWarning)
        project = load_project(path)
    changed_frames = tuple(
        str(w.message) for w in caught if issubclass(w.category, FrameChangedWarning)
    )
    new_params = set_parameters(project.params, params) if params else project.params
    corners = np.array(project.roi_corners if roi_corners is None else roi_corners, float)
    if corners.shape != (4, 2) or not np.isfinite(corners).all():
        raise ProjectError("the ROI needs 4 corners of finite (row, col) px")
    corrections = Corrections() if reset_corrections else project.corrections()
    grid_inputs = (new_params != project.params) or (roi_corners is not None)
    first = None
    if grid_inputs or delete or place or reset_corrections or estimate:
        new_params, corrections, first = _on_frame0(
            project, corners, new_params, corrections, delete, place, estimate=estimate
        )
    edited = project.updated(
        roi_corners=corners, params=new_params, corrections=corrections, notes=notes
    )
    changed = _changed_parts(project, edited)
    if not changed:  # the file stays as it is, its modification time too
        return EditReport(project, (), (), changed_frames)
    saved = save_project(edited, Path(os.path.abspath(path)))
    placed = _placed_lines(first, place) if first is not None else []
    return EditReport(saved, tuple(changed), tuple(placed), changed_frames)


def _on_frame0(
    project: Project,
    corners: np.ndarray,
    params: Parameters,
    corrections: Corrections,
    delete: list[Node],
    place: list[tuple[Node, tuple[float, float]]],
    *,
    estimate: bool,
) -> tuple[Parameters, Corrections, FirstFrame]:
    """The parameters, corrections and first frame of an edit, checked on frame 0."""
    image = _frame0(project)
    old = np.array(project.roi_corners)
    if not corrections.is_empty() and not np.array_equal(corners, old):
        before, after = (setup_first_frame(image, c, params) for c in (old, corners))
        if not _same_dots(before, after):
            raise ProjectError(
                "the new ROI lies on other dots than the old one, and the corrections "
                "name nodes of the old grid; add --reset-corrections (and correct the "
                "new grid again)"
            )
    # The grid as napari shows it for editing: the corrections so far applied.
    first = setup_first_frame(image, corners, params, corrections)
    corrections = _corrected(first, corrections, delete, place)
    if estimate:
        params = estimate_parameters(image, corners, params, corrections, rounded=True)
    # The engine's own check of the project as it will run (and the refined dots).
    return params, corrections, setup_first_frame(image, corners, params, corrections)


def _changed_parts(project: Project, edited: Project) -> list[str]:
    parts = [
        ("parameters", project.params != edited.params),
        ("ROI", project.roi_corners != edited.roi_corners),
        ("notes", project.notes != edited.notes),
        ("corrections", project.corrections() != edited.corrections()),
    ]
    return [name for name, differs in parts if differs]
