"""Shared test helpers: where the project's real test data live (never copied into the repo)."""

from pathlib import Path

import pytest

#: ``../shared/data`` relative to the project root (see its README.md for what each file is).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """The shared real-data folder; the test is skipped when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real test data not found at {SHARED_DATA} (expected ../shared/data)")
    return SHARED_DATA
