"""The package's layout keeps its rules: what each subpackage shows, and what stays private.

Import-linter (pyproject.toml) checks which package may import which; these tests check
the faces: every subpackage lists its public names once, the engine's top holds only its
entry points, and no module reaches into another module's private names.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

import napari_paperstrain

SRC = Path(napari_paperstrain.__file__).parent
#: The subpackages whose __init__ is their public face.
FACES = [
    "engine",
    "engine.io",
    "engine.detect",
    "engine.grid",
    "engine.track",
    "engine.geometry",
    "engine.strain",
    "engine.rig",
    "engine.synth",
    "cli",
    "project",
    "workflow",
    "gui",
]
#: The engine's own modules beside its subpackages: the entry points and what they share.
ENGINE_TOP = {"__init__", "_analysis", "_errors", "_params", "_pipeline"}


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


def _name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def test_the_engine_top_holds_only_its_entry_points():
    top = {p.stem for p in (SRC / "engine").glob("*.py")}
    assert top == ENGINE_TOP, f"move {sorted(top - ENGINE_TOP)} into a subpackage"


@pytest.mark.parametrize("face", FACES)
def test_each_face_lists_what_it_imports(face):
    module = importlib.import_module(f"napari_paperstrain.{face}")
    names = set(module.__all__)
    assert len(names) == len(module.__all__), "a name listed twice"
    for name in names:
        assert hasattr(module, name), f"{face}.__all__ lists {name}, which it does not have"


def test_no_name_is_the_public_name_of_two_faces():
    owner: dict[str, str] = {}
    for face in FACES:
        module = importlib.import_module(f"napari_paperstrain.{face}")
        for name in module.__all__:
            obj = getattr(module, name)
            # The same object under one name in two faces: one of them re-exports it.
            if not isinstance(obj, (str, int, float, tuple, frozenset)) and name in owner:
                other = importlib.import_module(f"napari_paperstrain.{owner[name]}")
                assert getattr(other, name) is not obj, f"{name}: {owner[name]} and {face}"
            owner.setdefault(name, face)


def test_implementation_modules_of_the_faces_are_private():
    for face in FACES:
        package = importlib.import_module(f"napari_paperstrain.{face}")
        for info in pkgutil.iter_modules(package.__path__):
            if not info.ispkg:
                assert info.name.startswith("_"), f"{face}.{info.name} is not private"


def test_no_module_imports_another_modules_private_names():
    found = []
    for path in _modules():
        me = _name(path)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom) or node.level or not node.module:
                continue
            if not node.module.startswith("napari_paperstrain"):
                continue
            if me == node.module or me.startswith(f"{node.module}."):
                continue  # a private module of the importer's own package
            for alias in node.names:
                if alias.name.startswith("_") and alias.name != "__version__":
                    found.append(f"{me}: {node.module}.{alias.name}")
    assert not found, found


def test_shells_reach_the_engine_only_through_its_faces():
    """Outside the engine, no import names an engine module that is private."""
    found = []
    for path in _modules():
        me = _name(path)
        if me.startswith("napari_paperstrain.engine"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                parts = name.split(".")
                if parts[:2] == ["napari_paperstrain", "engine"] and any(
                    p.startswith("_") for p in parts[2:]
                ):
                    found.append(f"{me}: {name}")
    assert not found, found
