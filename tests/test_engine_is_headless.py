"""The engine imports numpy, scipy, scikit-image and rawpy only: never Qt, napari, magicgui."""

import ast
import subprocess
import sys
from pathlib import Path

import napari_paperstrain.engine as engine

FORBIDDEN = ("qtpy", "PyQt5", "PyQt6", "PySide2", "PySide6", "napari", "magicgui", "vispy")


def test_engine_sources_import_no_gui_package():
    offenders = []
    for path in Path(engine.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in FORBIDDEN]
    assert offenders == []


def test_importing_the_engine_and_cli_loads_no_gui_module():
    code = (
        "import sys, napari_paperstrain.cli._main, napari_paperstrain.engine._pipeline, "
        "napari_paperstrain.engine.synth._verify, napari_paperstrain.engine.io._frames\n"
        f"bad = [m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}]\n"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
