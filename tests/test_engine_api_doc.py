"""docs/engine_api.md lists only names and parameters the engine has.

Every ``name(a, b)`` under a module's heading (or after ``module.py:`` in a list item) must
be a callable of that module taking parameters of those names, and every ``Class``:
fields list must be the dataclass's fields, complete and in order. The doc once listed
``Analysis.res_px_per_mm`` and a ``PoissonResult`` long after they were gone.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import itertools
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "engine_api.md"
_MODULE = re.compile(r"([\w/]+)\.py")
_CALL = re.compile(r"`((?:\w+\.)?\w+)\(([^)`]*)\)`")
_FIELDS = re.compile(r"`(\w+)`: fields ((?:`\w+`,?\s*)+)")


def _items() -> list[tuple[str, str]]:
    """(module, text) of every list item, a module being the heading's or the item's own."""
    out, module = [], None
    text = DOC.read_text()
    for block in re.split(r"\n(?=## |- )", text):
        head = block.splitlines()[0]
        if head.startswith("## "):
            found = _MODULE.search(head)
            module = found.group(1) if found else None
            continue
        if not head.startswith("- "):
            continue
        own = re.match(r"- ([\w/]+)\.py:", block)
        name = own.group(1) if own else module
        out.append((name and name.replace("/", "."), " ".join(block.split())))
    return out


def _calls():
    for module, text in _items():
        for name, args in _CALL.findall(text):
            params = [a.strip() for a in args.split(",") if a.strip()]
            yield pytest.param(module, name, params, id=f"{module}.{name}")


def _field_lists():
    for module, text in _items():
        for name, fields in _FIELDS.findall(text):
            yield pytest.param(module, name, re.findall(r"`(\w+)`", fields), id=name)


@pytest.mark.parametrize(("module", "name", "params"), list(_calls()))
def test_each_listed_function_exists_with_those_parameters(module, name, params):
    obj = importlib.import_module(f"napari_paperstrain.engine.{module}")
    for part in name.split("."):
        obj = getattr(obj, part)
    names = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
    assert params == names[: len(params)], f"{module}.{name}{tuple(names)}"


def _sections(doc: str) -> set[str]:
    lines = doc.splitlines()
    pairs = itertools.pairwise(lines)
    return {a.strip() for a, b in pairs if b.strip() and set(b.strip()) == {"-"}}


@pytest.mark.parametrize(("module", "name", "params"), list(_calls()))
def test_each_listed_function_has_numpydoc_sections(module, name, params):
    # Ruff checks the sections a docstring has (D4xx, D417), never that it has them.
    obj = importlib.import_module(f"napari_paperstrain.engine.{module}")
    for part in name.split("."):
        obj = getattr(obj, part)
    sections = _sections(inspect.getdoc(obj) or "")
    signature = inspect.signature(obj)
    if [p for p in signature.parameters if p not in ("self", "cls")]:
        assert "Parameters" in sections, f"{module}.{name}: no Parameters section"
    if signature.return_annotation not in (None, "None"):
        assert sections & {"Returns", "Yields"}, f"{module}.{name}: no Returns section"


@pytest.mark.parametrize(("module", "name", "fields"), list(_field_lists()))
def test_each_listed_dataclass_has_exactly_those_fields(module, name, fields):
    cls = getattr(importlib.import_module(f"napari_paperstrain.engine.{module}"), name)
    assert fields == [f.name for f in dataclasses.fields(cls)]


def test_the_doc_lists_the_main_steps():
    assert len(list(_calls())) >= 25 and len(list(_field_lists())) == 3
