"""Shared test helpers: where the project's real test data live (never copied into the repo).

The helper modules beside this file (``_frames``, ``_fuzz``, ``_results``, ``_rig_lab``)
are imported by name: pytest puts this folder on ``sys.path`` when it loads this file.
"""

import os
from pathlib import Path

import pytest
from hypothesis import settings

from _rig_lab import write_rig_lab

# Property tests draw the same examples on every run and machine (a failure in CI is one
# anyone can rerun), and keep no example database in the repository. HYPOTHESIS_PROFILE=
# explore draws new ones, for a deliberate search.
settings.register_profile("repro", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repro"))

#: ``../shared/data`` relative to the project root (see its README.md for what each file is).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session", autouse=True)
def _frame_hash_cache(tmp_path_factory):
    """The frames' digest cache (project/_hash_cache.py) in a test folder, not the user's."""
    before = os.environ.get("PAPERSTRAIN_CACHE_DIR")
    os.environ["PAPERSTRAIN_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if before is None:
        del os.environ["PAPERSTRAIN_CACHE_DIR"]
    else:
        os.environ["PAPERSTRAIN_CACHE_DIR"] = before


@pytest.fixture
def shared_data() -> Path:
    """The shared real-data folder; the test is skipped when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real test data not found at {SHARED_DATA} (expected ../shared/data)")
    return SHARED_DATA


@pytest.fixture(scope="module")
def rig_lab(tmp_path_factory):
    """``lab/frames/IMG_*.tif`` and ``lab/machine.csv`` of the generated rig test."""
    return write_rig_lab(tmp_path_factory.mktemp("rig") / "lab")
