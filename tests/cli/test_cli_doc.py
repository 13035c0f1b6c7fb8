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
    return _flatten(dict(sub.choices))


def _flatten(choices: dict[str, argparse.ArgumentParser]) -> dict[str, argparse.ArgumentParser]:
    """Commands with sub-commands (``project new``, ...) as one entry each."""
    out = {}
    for name, parser in choices.items():
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if subs:
            out.update({f"{name} {k}": v for k, v in _flatten(dict(subs[0].choices)).items()})
        else:
            out[name] = parser
    return out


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
    # Each row's first cell names the flag, in all its spellings (`-o P.json`, `--out ...`).
    cells = [line.split("|")[1] for line in section.splitlines() if line.startswith("| `")]
    missing = [f for f in flags if not any(f"`{f}" in cell for cell in cells)]
    assert not missing, f"docs/cli.md, {command}: no row for {missing}"
