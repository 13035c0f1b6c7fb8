"""The Examples sections of the engine's docstrings run and give what they show."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import napari_paperstrain.engine as engine

MODULES = sorted(m.name for m in pkgutil.iter_modules(engine.__path__))


def _run(name: str) -> doctest.TestResults:
    module = importlib.import_module(f"{engine.__name__}.{name}")
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    return doctest.testmod(module, optionflags=flags, verbose=False, report=True)


@pytest.mark.parametrize("name", MODULES)
def test_examples_of_each_engine_module(name):
    assert _run(name).failed == 0


def test_the_tracker_example_is_run():
    """Guards against the examples silently not being collected."""
    assert _run("tracker").attempted >= 3
