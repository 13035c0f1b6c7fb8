"""Local strains at chosen grid nodes, frame by frame, to plot against the machine's force.

The mean strains Sx, Sy average the local deformations over the whole grid; a paper
sample does not strain evenly (the zone that will tear strains most), so the issue's
force-strain plot also follows single nodes. The local fields are those of
:mod:`.strain` (eqs. 6 to 8 and the tensor, over a base of ``2 m`` pitches), as an
analysis holds them or as ``fields.npz`` stores them; the force per frame is the
machine's at each frame's synchronised time (:func:`.rig.force_at`, kept by
:func:`.rig.run_rig` as ``RigResult.force_n``).

A node is ``(row, col)`` of the grid, 0-based, as ``grid_row`` and ``grid_col`` of
``markers.csv``. A curve follows one node, the mean over a small region of nodes, the
node nearest the grid's centre or the node with the largest final strain
(:class:`NodeChoice`). A value is NaN in a frame where the strain at the node is not
defined: within ``m`` pitches of the grid's edge (for ``eps_x`` the left and right
edges, for ``eps_y`` the top and bottom ones, for the tensor all four), or a dot of its
base lost.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # typing only: the pipeline is not needed to read fields.npz
    from napari_paperstrain.engine._analysis import Analysis
    from napari_paperstrain.engine.strain._strain import StrainResult

from napari_paperstrain.engine._errors import LocalStrainError

__all__ = [
    "COMPONENTS",
    "DEFAULT_NODES",
    "LocalCurve",
    "NodeChoice",
    "centre_node",
    "local_curves",
    "local_strain",
    "max_strain_node",
    "strain_fields",
]

#: The local fields of a curve: the tensor's ``exx``, ``eyy``, ``exy`` (tensor shear) and
#: eq. 8's ``eps_x``, ``eps_y`` (whose grid means are Sx, Sy).
COMPONENTS = ("exx", "eyy", "exy", "eps_x", "eps_y")


@dataclass(frozen=True)
class NodeChoice:
    """Which grid nodes a local curve follows.

    Attributes
    ----------
    kind : {'centre', 'max', 'node', 'region'}
        The node nearest the grid's centre (:func:`centre_node`), the node with the
        largest final ``eyy`` (:func:`max_strain_node`), one given node, or the mean over
        a region of nodes.
    first, last : (int, int) or None
        (row, col) of the node, or the region's first and last nodes (inclusive); None
        for ``'centre'`` and ``'max'``.
    """

    kind: Literal["centre", "max", "node", "region"]
    first: tuple[int, int] | None = None
    last: tuple[int, int] | None = None

    @classmethod
    def node(cls, row: int, col: int) -> NodeChoice:
        """Node (row, col).

        Parameters
        ----------
        row, col : int
            The node, 0-based as ``grid_row``, ``grid_col`` of ``markers.csv``.

        Returns
        -------
        NodeChoice
            Of kind ``"node"``, ``first == last == (row, col)``.
        """
        return cls("node", (int(row), int(col)), (int(row), int(col)))

    @classmethod
    def region(cls, r0: int, c0: int, r1: int, c1: int) -> NodeChoice:
        """The nodes from (r0, c0) to (r1, c1), inclusive, in either order.

        Parameters
        ----------
        r0, c0, r1, c1 : int
            Two opposite corner nodes of the region.

        Returns
        -------
        NodeChoice
            Of kind ``"region"``, ``first`` the smaller row and column, ``last`` the larger.
        """
        rows, cols = sorted((int(r0), int(r1))), sorted((int(c0), int(c1)))
        return cls("region", (rows[0], cols[0]), (rows[1], cols[1]))


#: The curves drawn when none is asked for: the centre node and the most strained one.
DEFAULT_NODES = (NodeChoice("centre"), NodeChoice("max"))


@dataclass(frozen=True, eq=False)
class LocalCurve:
    """The local strains of one node (or region) through the sequence.

    Attributes
    ----------
    kind : str
        As :attr:`NodeChoice.kind`.
    first, last : (int, int)
        (row, col) of the node followed (``first == last``), or the region's corners.
    strains : dict of str to ndarray (F,)
        Each of :data:`COMPONENTS` per frame (fractions; a region's mean over its nodes
        with a value), NaN where not defined.
    valid_nodes : ndarray (F,) of int
        Nodes with an ``eyy`` value in each frame (0 or 1 for a single node).
    force_n : ndarray (F,) or None
        The machine's force at each frame, when given.
    """

    kind: str
    first: tuple[int, int]
    last: tuple[int, int]
    strains: dict[str, np.ndarray]
    valid_nodes: np.ndarray
    force_n: np.ndarray | None = None

    @property
    def label(self) -> str:
        """A short legend text: ``'centre (3, 4)'``, ``'nodes (2-4, 2-5)'``."""
        (r0, c0), (r1, c1) = self.first, self.last
        if self.kind == "region":
            return f"nodes ({r0}-{r1}, {c0}-{c1})"
        return f"{self.kind} ({r0}, {c0})"


def strain_fields(
    source: Analysis | StrainResult | Mapping[str, ArrayLike],
) -> dict[str, np.ndarray]:
    """The local strain fields (F, R, C) of an analysis, its strains or its ``fields.npz``.

    Parameters
    ----------
    source : Analysis, StrainResult or mapping
        A mapping (e.g. ``np.load("fields.npz")``) needs the keys of :data:`COMPONENTS`.

    Returns
    -------
    dict of str to ndarray (F, R, C)
    """
    strain = getattr(source, "strain", source)
    if isinstance(strain, Mapping):  # NpzFile is one
        missing = [k for k in COMPONENTS if k not in strain]
        if missing:
            raise LocalStrainError(f"strain fields without {', '.join(missing)}; give fields.npz")
        return {k: np.asarray(strain[k], dtype=float) for k in COMPONENTS}
    t = strain.tensor
    out = {"exx": t["exx"], "eyy": t["eyy"], "exy": t["exy"]}
    out |= {"eps_x": strain.eps_x, "eps_y": strain.eps_y}
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}


def _defined(fields: Mapping[str, np.ndarray], component: str) -> np.ndarray:
    if component not in fields:
        raise LocalStrainError(f"no strain component {component!r}; one of {COMPONENTS}")
    return np.isfinite(fields[component])


def centre_node(fields: Mapping[str, np.ndarray], component: str = "eyy") -> tuple[int, int]:
    """The node nearest the grid's centre whose local strain is defined in frame 0.

    The first in (row, col) order among equally near nodes. On an even grid the centre
    falls between nodes, and a node at it may have lost a dot of its base.

    Parameters
    ----------
    fields : mapping of str to ndarray (F, R, C)
        Local strain fields by name (a ``fields.npz``, or an analysis'
        :func:`strain_fields`).
    component : str, optional
        The field that must be defined, one of :data:`COMPONENTS`.

    Returns
    -------
    (int, int)
        (grid_row, grid_col) of the node.

    Raises
    ------
    LocalStrainError
        No node has a local strain (a grid under ``2 m + 1`` nodes wide or long).
    """
    ok = _defined(fields, component)[0]
    if not ok.any():
        raise LocalStrainError(
            f"no grid node has a local strain in frame 0 (grid {ok.shape[0]} x {ok.shape[1]}); "
            "choose a larger ROI or a smaller strain base"
        )
    rows, cols = np.nonzero(ok)
    r_mid, c_mid = (ok.shape[0] - 1) / 2, (ok.shape[1] - 1) / 2
    i = int(np.argmin((rows - r_mid) ** 2 + (cols - c_mid) ** 2))
    return int(rows[i]), int(cols[i])


def max_strain_node(
    fields: Mapping[str, np.ndarray], component: str = "eyy", frame: int | None = None
) -> tuple[int, int]:
    """The node with the largest local strain in the final frame (or in ``frame``).

    The final frame is the last one in which any node has a strain: after a break the
    markers are lost, and the frame before it shows where the sample strained most.

    Parameters
    ----------
    fields : mapping of str to ndarray (F, R, C)
        Local strain fields by name (a ``fields.npz``, or an analysis'
        :func:`strain_fields`).
    component : str, optional
        The field that must be defined, one of :data:`COMPONENTS`.
    frame : int, optional
        The frame to look in (default: the last frame in which any node has a strain).

    Returns
    -------
    (int, int)
        (grid_row, grid_col) of the node with the largest ``component``.

    Raises
    ------
    LocalStrainError
        No node has a local strain.
    """
    ok = _defined(fields, component)
    frames = np.flatnonzero(ok.any(axis=(1, 2)))
    if frame is None:
        if not len(frames):
            raise LocalStrainError("no grid node has a local strain in any frame; track first")
        frame = int(frames[-1])
    if not ok[frame].any():
        raise LocalStrainError(f"no grid node has a local strain in frame {frame}")
    values = np.where(ok[frame], fields[component][frame], -np.inf)
    r, c = np.unravel_index(int(np.argmax(values)), values.shape)
    return int(r), int(c)


def _check(shape: tuple[int, int], node: tuple[int, int]) -> None:
    if not (0 <= node[0] < shape[0] and 0 <= node[1] < shape[1]):
        raise LocalStrainError(
            f"node ({node[0]}, {node[1]}) is outside the {shape[0]} x {shape[1]} grid; "
            f"give a row in 0..{shape[0] - 1} and a column in 0..{shape[1] - 1}"
        )


def local_strain(
    fields: Mapping[str, np.ndarray],
    first: tuple[int, int],
    last: tuple[int, int] | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Each local strain of one node, or the mean over a region of nodes, per frame.

    Parameters
    ----------
    fields : mapping of str to ndarray (F, R, C)
        :func:`strain_fields`.
    first : (int, int)
        (row, col) of the node, or of the region's first node.
    last : (int, int), optional
        The region's last node (inclusive); default ``first``.

    Returns
    -------
    strains : dict of str to ndarray (F,)
        Each of :data:`COMPONENTS`; a region's mean over its nodes with a value; NaN in
        frames where no node of it has one.
    valid_nodes : ndarray (F,) of int
        The nodes with an ``eyy`` value per frame.

    Raises
    ------
    LocalStrainError
        A node outside the grid.
    """
    last = first if last is None else last
    shape = fields["eyy"].shape[1:]
    _check(shape, first)
    _check(shape, last)
    (r0, c0), (r1, c1) = first, last
    box = (slice(None), slice(min(r0, r1), max(r0, r1) + 1), slice(min(c0, c1), max(c0, c1) + 1))
    strains = {}
    for key in COMPONENTS:
        values = fields[key][box]
        count = np.isfinite(values).sum(axis=(1, 2))
        total = np.nansum(values, axis=(1, 2))
        strains[key] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    valid = np.isfinite(fields["eyy"][box]).sum(axis=(1, 2)).astype(int)
    return strains, valid


def local_curves(
    source: Analysis | StrainResult | Mapping[str, ArrayLike],
    choices: Sequence[NodeChoice] = DEFAULT_NODES,
    force_n: np.ndarray | None = None,
) -> list[LocalCurve]:
    """The local strain curves of ``choices``, with the force per frame.

    Parameters
    ----------
    source : Analysis, StrainResult or mapping
        The local strain fields (:func:`strain_fields`).
    choices : sequence of NodeChoice
        Default: the centre node and the node with the largest final ``eyy``.
    force_n : ndarray (F,), optional
        The machine's force per frame (``RigResult.force_n``).

    Returns
    -------
    list of LocalCurve
        In the order of ``choices``.

    Raises
    ------
    LocalStrainError
        A node outside the grid, or no node with a local strain, or a force of another
        length than the frames.
    """
    fields = strain_fields(source)
    n_frames = fields["eyy"].shape[0]
    if force_n is not None and len(force_n) != n_frames:
        raise LocalStrainError(f"{len(force_n)} forces for {n_frames} frames; sync the log first")
    curves = []
    for choice in choices:
        if choice.kind == "centre":
            first = last = centre_node(fields)
        elif choice.kind == "max":
            first = last = max_strain_node(fields)
        elif choice.first is not None:
            first, last = choice.first, choice.last or choice.first
        else:
            raise LocalStrainError(f"a {choice.kind!r} curve needs its node (row, col)")
        strains, valid = local_strain(fields, first, last)
        force = None if force_n is None else np.asarray(force_n, dtype=float)
        curves.append(LocalCurve(choice.kind, first, last, strains, valid, force))
    return curves
