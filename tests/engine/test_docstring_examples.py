"""The Examples sections of the engine's docstrings run and give what they show."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import napari_paperstrain.engine as engine

MODULES = sorted(
    m.name.removeprefix(f"{engine.__name__}.")
    for m in pkgutil.walk_packages(engine.__path__, prefix=f"{engine.__name__}.")
)
_FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _examples(name: str) -> int:
    module = importlib.import_module(f"{engine.__name__}.{name}")
    return sum(len(test.examples) for test in doctest.DocTestFinder().find(module))


#: The modules whose docstrings hold examples; each is run, and must run some.
WITH_EXAMPLES = [name for name in MODULES if _examples(name)]


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_examples_of_each_engine_module(name):
    module = importlib.import_module(f"{engine.__name__}.{name}")
    result = doctest.testmod(module, optionflags=_FLAGS, verbose=False, report=True)
    assert result.attempted == _examples(name) > 0 and result.failed == 0


def test_the_pipeline_and_tracker_examples_are_collected():
    """Guards against the examples silently not being found (a module renamed, say)."""
    assert {"_pipeline", "track._tracker"} <= set(WITH_EXAMPLES)
