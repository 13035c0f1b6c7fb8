"""Write the command reference of docs/cli.md from the ``paperstrain`` parser itself.

Each ``### command`` section keeps its opening paragraphs (written by hand); its usage
block and flag tables, up to the next heading, are made from the parser, so that the page
lists every flag as the command line has it (tests/cli/test_cli_doc.py checks it does).
A command with no section gets one, before ``## Output files``.

    python scripts/cli_reference.py           # print what would change
    python scripts/cli_reference.py --write   # update docs/cli.md
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from pathlib import Path

from napari_paperstrain.cli import build_parser

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
COLUMNS = 80  # the usage block wraps as argparse does in an 80-column terminal


def _subparsers() -> argparse._SubParsersAction:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub


def _commands() -> dict[str, argparse.ArgumentParser]:
    return _flatten(dict(_subparsers().choices))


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


def _summaries() -> dict[str, str]:
    out = {}
    for action in _subparsers()._choices_actions:
        out[action.dest] = action.help or ""
        parser = _subparsers().choices[action.dest]
        for sub in (a for a in parser._actions if isinstance(a, argparse._SubParsersAction)):
            for inner in sub._choices_actions:
                out[f"{action.dest} {inner.dest}"] = inner.help or ""
    return out


def _code(text: str) -> str:
    """Placeholders such as <project> as code: Markdown would take them for HTML."""
    return re.sub(r"(?<!`)(<[\w .-]+>)(?!`)", r"`\1`", text)


def _flag(action: argparse.Action) -> str:
    if not action.option_strings:
        name = action.dest if action.metavar is None else str(action.metavar)
        return f"{name} ..." if action.nargs in ("+", "*") else name
    if action.nargs == 0:
        return "`, `".join(action.option_strings)
    metavar = action.metavar or (
        "{" + ",".join(map(str, action.choices)) + "}" if action.choices else action.dest.upper()
    )
    return "`, `".join(f"{name} {metavar}" for name in action.option_strings)


def _table(actions: list[argparse.Action]) -> list[str]:
    rows = ["| flag | meaning |", "| --- | --- |"]
    for action in actions:
        meaning = _code(" ".join((action.help or "").split()).replace("|", "\\|"))
        if "%(default)" in meaning:
            meaning = meaning % {"default": action.default}
        rows.append(f"| `{_flag(action)}` | {meaning} |")
    return rows


def generated(parser: argparse.ArgumentParser, kept: dict[str, str] | None = None) -> list[str]:
    """The usage block and the flag tables of one command, as lines.

    ``kept`` maps a group's title to the heading line the page has for it (with links).
    """
    import os

    os.environ["COLUMNS"] = str(COLUMNS)
    usage = parser.format_usage().strip()
    lines = ["```", usage, "```"]
    for group in parser._action_groups:
        actions = [a for a in group._group_actions if not isinstance(a, argparse._HelpAction)]
        if not actions:
            continue
        title = {"positional arguments": "Arguments", "options": "Options"}.get(
            group.title or "", group.title or ""
        )
        heading = f"{title}:" if not group.description else f"{title} ({group.description}):"
        heading = (kept or {}).get(title.split(" (")[0].lower(), heading[0].upper() + heading[1:])
        lines += ["", heading, "", *_table(actions)]
    return lines


def rewrite(text: str) -> str:
    """docs/cli.md with every command's generated part made anew."""
    commands = _commands()
    out: list[str] = []
    lines = text.splitlines()
    i = 0
    seen = set()
    while i < len(lines):
        line = lines[i]
        name = line[4:].strip() if line.startswith("### ") else None
        if name in commands:
            seen.add(name)
            out.append(line)
            i += 1
            while i < len(lines) and not lines[i].startswith("```"):
                if lines[i].startswith(("#", "```")):
                    break
                out.append(lines[i])
                i += 1
            kept = {}
            while i < len(lines) and not lines[i].startswith(("### ", "## ", "# ")):
                if lines[i].endswith(":") and not lines[i].startswith("|"):
                    kept[lines[i].split(" (")[0].rstrip(":").lower()] = lines[i]
                i += 1
            out += [*generated(commands[name], kept), ""]
            continue
        if line.startswith("## Output files"):
            for missing in [c for c in commands if c not in seen and f"### {c}" not in text]:
                parser = commands[missing]
                summary = (parser.description or _summaries().get(missing, "")).strip()
                out += [f"### {missing}", "", summary[0].upper() + summary[1:] + ".", ""]
                out += [*generated(parser), ""]
                seen.add(missing)
        out.append(line)
        i += 1
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--write", action="store_true", help="update docs/cli.md")
    write = args.parse_args(argv).write
    old = DOC.read_text()
    new = rewrite(old)
    if write:
        DOC.write_text(new)
    else:
        sys.stdout.writelines(difflib.unified_diff(old.splitlines(True), new.splitlines(True)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
