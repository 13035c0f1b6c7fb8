"""Fuzzing helpers: damaged JSON documents, and the readers' "result or own error" checks.

Each reader (frames, machine logs, project files) must return a valid result or raise its
own one-line error (FrameError, MachineError, ProjectError); the ``*_or_*_error`` helpers
check that on one file and return the result, or ``None`` after a checked error.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

from napari_paperstrain.engine import FrameError, MachineError
from napari_paperstrain.engine.io import MachineLog, read_frame, read_machine_log
from napari_paperstrain.project import FrameChangedWarning, Project, ProjectError, load_project


def json_values(max_list: int, max_leaves: int) -> st.SearchStrategy[Any]:
    """Any JSON value: ``None``, booleans, numbers, short strings, lists and objects.

    Parameters
    ----------
    max_list : int
        Most items in one list.
    max_leaves : int
        Most scalar values in one drawn value.
    """
    return st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
        lambda inner: (
            st.lists(inner, max_size=max_list) | st.dictionaries(st.text(max_size=8), inner)
        ),
        max_leaves=max_leaves,
    )


def locations(doc: Any, where: tuple = ()) -> Iterator[tuple]:
    """The key paths of ``doc`` and of every value inside it, ``where`` first."""
    yield where
    children = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    )
    for key, value in children:
        yield from locations(value, (*where, key))


def at(doc: Any, where: tuple) -> Any:
    """The value of ``doc`` at the key path ``where``."""
    for key in where:
        doc = doc[key]
    return doc


def damage_at(
    draw: st.DrawFn,
    doc: Any,
    where: tuple,
    source: Any,
    values: st.SearchStrategy[Any],
    keys: st.SearchStrategy[str],
) -> None:
    """Replace, delete, or add a sibling of, the value of ``doc`` at ``where``, in place.

    Parameters
    ----------
    draw : callable
        The ``draw`` of a :func:`hypothesis.strategies.composite` strategy.
    doc : dict or list
        The document to damage; ``where`` is a path of it, not the empty one.
    where : tuple
        The key path of the value to damage.
    source : dict or list
        Where a replacement may also come from (any value inside it).
    values : SearchStrategy
        The new values (replacements and additions).
    keys : SearchStrategy
        The keys of values added to an object.
    """
    parent = at(doc, where[:-1])
    action = draw(st.sampled_from(["replace", "delete", "add"]))
    if action == "replace":  # by anything, or by a value from elsewhere in ``source``
        elsewhere = st.sampled_from(list(locations(source))).map(lambda w: at(source, w))
        parent[where[-1]] = copy.deepcopy(draw(values | elsewhere))
    elif action == "delete":
        del parent[where[-1]]
    elif isinstance(parent, dict):
        parent[draw(keys)] = draw(values)
    else:
        parent.insert(draw(st.integers(0, len(parent))), draw(values))


def load_or_project_error(path: Path) -> Project | None:
    """The project at ``path`` (changed frames allowed), or ``None`` on a one-line ProjectError."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FrameChangedWarning)
            project = load_project(path)
    except ProjectError as exc:
        assert len(str(exc).splitlines()) == 1
        return None
    assert isinstance(project, Project)
    return project


def read_or_frame_error(path: Path) -> np.ndarray | None:
    """The frame at ``path`` (finite float32 in [0, 1]), or ``None`` on a FrameError.

    The error must be one line naming the file.
    """
    try:
        frame = read_frame(path)
    except FrameError as exc:
        assert "\n" not in str(exc) and path.name in str(exc)
        return None
    assert frame.dtype == np.float32 and frame.ndim == 2
    assert np.isfinite(frame).all() and 0.0 <= frame.min() <= frame.max() <= 1.0
    return frame


def read_or_machine_error(path: Path) -> MachineLog | None:
    """The machine log at ``path`` (columns of one length, not empty), or ``None``.

    ``None`` after a one-line MachineError.
    """
    try:
        log = read_machine_log(path)
    except MachineError as exc:
        assert "\n" not in str(exc)
        return None
    assert len(log.time_s) == len(log.force_n) == len(log.crosshead_mm) > 0
    return log
