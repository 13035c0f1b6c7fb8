"""Every test the docs name (`tests/file.py::test_name`, then `::other` on the same line)
exists in the file named: docs/robustness.md says which test holds each bad input to its
message, and a test moved to another file left three of its rows pointing nowhere.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
_REF = re.compile(r"(tests/[\w/]+\.py)?::(\w+)(?:\[[^\]]*\])?")


def _references():
    for doc in DOCS:
        for number, line in enumerate(doc.read_text().splitlines(), 1):
            current = None  # "`::name`" continues the file named last on its line
            for token in re.findall(r"`([^`]+)`", line):
                found = _REF.fullmatch(token)
                if found is None:
                    for path in re.findall(r"tests/[\w/]+\.py", token):
                        yield pytest.param(path, None, id=f"{doc.name}:{number}:{path}")
                    continue
                current = found.group(1) or current
                where = f"{doc.name}:{number}"
                yield pytest.param(current, found.group(2), id=f"{where}:{token}")


@pytest.mark.parametrize(("path", "name"), list(_references()))
def test_the_test_a_doc_names_exists(path, name):
    assert path is not None, f"`::{name}` follows no `tests/....py::` on its line"
    source = ROOT / path
    assert source.is_file(), f"no file {path}"
    if name is not None:
        assert re.search(rf"^\s*def {name}\(", source.read_text(), re.M), f"no {name} in {path}"


def test_the_docs_name_tests():
    assert len(list(_references())) > 50  # the pattern still finds the references
