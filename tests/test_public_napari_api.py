"""The plugin uses napari's public API only: no private module, attribute or global viewer."""

from __future__ import annotations

import ast
from pathlib import Path

import napari_paperstrain

SOURCES = sorted(Path(napari_paperstrain.__file__).parent.rglob("*.py"))
# napari's private handles on its Qt window, and the global viewer a plugin must not use
# (its widgets are given their viewer).
PRIVATE_ATTRIBUTES = {"_qt_window", "_qt_viewer", "_qt_window_instance", "current_viewer"}


def _private_napari_uses(tree: ast.AST) -> list[str]:
    found = []
    for node in ast.walk(tree):
        modules = []
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules = [node.module]
            found += [a.name for a in node.names if a.name in PRIVATE_ATTRIBUTES]
        for module in modules:
            parts = module.split(".")
            if parts[0] == "napari" and any(p.startswith("_") for p in parts[1:]):
                found.append(module)
        if isinstance(node, ast.Attribute) and node.attr in PRIVATE_ATTRIBUTES:
            found.append(node.attr)
    return found


def test_no_private_napari_module_or_attribute():
    assert len(SOURCES) > 40
    offenders = {
        str(path.name): uses
        for path in SOURCES
        if (uses := _private_napari_uses(ast.parse(path.read_text())))
    }
    assert offenders == {}


def test_the_check_finds_what_it_looks_for():
    code = (
        "import napari._qt.qt_main_window\n"
        "from napari import current_viewer\n"
        "from napari.layers._source import Source\n"
        "viewer.window._qt_window.close()\n"
    )
    assert _private_napari_uses(ast.parse(code)) == [
        "napari._qt.qt_main_window",
        "current_viewer",
        "napari.layers._source",
        "_qt_window",
    ]
