"""docs/cli.md lists every flag of every ``paperstrain`` command, as the parser has it.

The command line is a contract other tools rely on: a flag added to the parser and not
to its reference page is a flag nobody finds.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from napari_paperstrain.cli import build_parser

DOC = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _sections() -> dict[str, str]:
    """Each ``### command`` section of the page, up to the next heading of its level."""
    out, name = {}, None
    for line in DOC.read_text().splitlines():
        if line.startswith("### "):
            name = line[4:].strip()
            out[name] = ""
        elif line.startswith(("## ", "# ")):
            name = None
        elif name is not None:
            out[name] += line + "\n"
    return out


def test_every_command_has_its_section():
    assert set(_commands()) <= set(_sections())


@pytest.mark.parametrize("command", sorted(_commands()))
def test_every_flag_is_in_its_commands_section(command):
    section = _sections().get(command, "")
    parser = _commands()[command]
    flags = [
        flag
        for action in parser._actions
        if not isinstance(action, argparse._HelpAction)
        for flag in action.option_strings
    ]
    assert flags, command  # the parser still has flags to check
    missing = [f for f in flags if f"| `{f}" not in section]
    assert not missing, f"docs/cli.md, {command}: no row for {missing}"
