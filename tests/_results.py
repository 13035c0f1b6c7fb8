"""Results folders in the tests: two runs' standard results compared file by file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def assert_same_results(a: Path, b: Path) -> None:
    """The results folders ``a`` and ``b`` hold the same standard results.

    The same bytes in ``markers.csv`` and ``strain.csv``, the same ``summary.json``, and
    the same arrays under the same names in ``fields.npz``.
    """
    for name in ("markers.csv", "strain.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    summary_a, summary_b = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert summary_a == summary_b
    with np.load(a / "fields.npz") as fa, np.load(b / "fields.npz") as fb:
        assert set(fa.files) == set(fb.files)
        for key in fa.files:
            np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)
