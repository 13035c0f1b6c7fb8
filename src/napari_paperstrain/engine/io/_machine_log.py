"""Testing-machine exports to a :class:`MachineLog` of time (s), force (N) and crosshead (mm).

The layout is found, not configured, so Zwick testXpert CSV/TXT, Instron Bluehill, MTS 793 and
plain CSV exports read alike. Bytes: UTF-8 (BOM or not), UTF-16 with its BOM, else Latin-1;
lines UTF-8-decoded twice
("PrÃ¼fzeit", some testXpert TXT files) are repaired. Delimiter: tab, ';' or ',', the
one giving the longest run of rows of two or more numbers with equal field counts; decimal
mark ',' when that table's numbers use it. The table is that run, extended upwards over rows
that are mostly numbers and downwards to a blank row or a change in field count; every cell
must be a number or empty (NaN). The row above holds names, or units when it is unit symbols
(``s``, ``(kN)``; names are then the row above that), else units come with the names
(``Kraft [kN]``). Lines above are ``key, value[, unit]``: width, thickness, clamp and gauge
length, test speed, pre-load and date are recognised in German and English (``metadata``).

Time, force and crosshead are found by German and English name synonyms (set-point channels
excluded) or named with ``time=``, ``force=``, ``crosshead=`` (column name or 0-based field
index; ``--log-columns`` on the command line), then converted to s, N and mm by their
units; a column without a unit is taken as in s, N or mm (else give ``units=``, which has
no command-line flag: there the file's own units are used). Other columns stay
unconverted in ``channels``. Anything wrong raises :class:`MachineError` with a one-line
message.

The time must run forwards: a time that runs backwards (a reset, two tests in one file),
a repeated time with other values, or a time, force or crosshead column whose name two
columns share is refused with the data row (1-based, the table's first row is row 1) or
the column, unless ``segment`` takes the first or last run of rising time.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import unicodedata
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from napari_paperstrain.engine._errors import MachineError

_TIME = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0}
_LBF, _KGF = 4.4482216152605, 9.80665  # exact by definition
# In a force column "lb" can only be pound-force, and "kp" is the kilopond (kgf) of older
# German machines.
_FORCE = {"N": 1.0, "kN": 1e3, "mN": 1e-3, "MN": 1e6, "daN": 10.0, "lbf": _LBF, "lb": _LBF,
          "lbs": _LBF, "kgf": _KGF, "kp": _KGF, "gf": 1e-3 * _KGF}  # fmt: skip
_LENGTH = {"mm": 1.0, "m": 1e3, "cm": 10.0, "µm": 1e-3, "μm": 1e-3, "um": 1e-3, "in": 25.4}
_SPEED = {"mm/min": 1.0, "mm/s": 60.0, "m/min": 1e3, "µm/s": 0.06, "um/s": 0.06, "in/min": 25.4}
_OTHER_UNITS = {"%", "mm/mm", "MPa", "N/mm²", "N/mm2", "GPa", "kN/m", "N/m", "°C", "V", "Nm", "d"}
_KNOWN_UNITS = {*_TIME, *_FORCE, *_LENGTH, *_SPEED, *_OTHER_UNITS}
_ROLE_UNITS = {"time": ("s", _TIME), "force": ("N", _FORCE), "crosshead": ("mm", _LENGTH)}
_ROLE_KEYS = {"time_s": "time", "force_n": "force", "crosshead_mm": "crosshead"}
# Name patterns on normalised names, tried tier by tier: an exact name beats a loose one.
_ROLE_PATTERNS = {
    "time": (r"pruefzeit|testzeit|versuchszeit|test time", r"\w*zeit|time",
             r".*\b(\w*zeit|time)\b.*"),
    "force": (r"standardkraft|standard force", r"\w*kraft|force|load",
              r".*\b(\w*kraft|force|load)\b.*"),
    "crosshead": (r"standardweg|standard travel", r"(traverse|traversenweg|crosshead)\b.*",
                  r"(position|extension|displacement|elongation|stroke|weg|maschine|machine)",
                  r".*\b(\w*weg|traverse\w*|crosshead|position|extension|displacement"
                  r"|stroke|maschine|machine|actuator)\b.*"),
}  # fmt: skip
_NOT_MEASURED = re.compile(r".*\b(soll\w*|setpoint|set point|command|target|vorkraft|preload)\b")
_METADATA = (  # key, normalised header-key pattern, unit table (None: kept as text)
    ("width_mm", r"(proben)?breite( b0)?|(specimen )?width( b0)?", _LENGTH),
    ("thickness_mm", r"(proben)?dicke( a0)?|(specimen )?thickness( a0)?", _LENGTH),
    ("clamp_length_mm", r"einspannlaenge|versuchslaenge|(clamp|grip|test) (length|separation)",
     _LENGTH),
    ("gauge_length_mm", r"messlaenge( \w+)?|(extensometer )?gauge length", _LENGTH),
    ("test_speed_mm_min", r"pruefgeschwindigkeit|(test |crosshead )?(speed|rate)", _SPEED),
    ("preload_n", r"vorkraft|pre ?load( force)?", _FORCE),
    ("date", r"datum|date|pruefdatum|test date|datum uhrzeit|date time", None),
)  # fmt: skip
_NUMBER = r'"?[+-]?(?:[0-9]+(?:[{0}][0-9]*)?|[{0}][0-9]+)(?:[eE][+-]?[0-9]+)?"?'
_DELIMITERS = ("\t", ";", ",")
_MOJIBAKE = re.compile("[ÃÂ][\u0080-\u00bf]")
_DIGIT = re.compile("[0-9]")


@dataclass(frozen=True, eq=False)
class MachineLog:
    """One test as logged by the machine, in s, N and mm.

    Attributes
    ----------
    time_s, force_n, crosshead_mm : ndarray (n,)
        The three recognised channels, converted; empty cells are NaN.
    channels : dict of str to ndarray
        Every other column, by its source name, in its source unit (see ``units``).
    units : dict of str to str
        Source column name to the unit the file gives ('' when none).
    metadata : dict
        Recognised header values: ``width_mm``, ``thickness_mm``, ``clamp_length_mm``,
        ``gauge_length_mm``, ``test_speed_mm_min``, ``preload_n`` (floats, converted) and
        ``date`` (text), those the header gives with a convertible unit.
    header : dict of str to str
        Every header line as key to the rest of the line, verbatim.
    source : Path or None
    columns : dict of str to str
        ``time_s``, ``force_n``, ``crosshead_mm`` to the source column each came from.
    """

    time_s: np.ndarray
    force_n: np.ndarray
    crosshead_mm: np.ndarray
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, object] = field(default_factory=dict)
    header: dict[str, str] = field(default_factory=dict)
    source: Path | None = None
    columns: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.time_s)


def _norm(text: str) -> str:
    """Lower-case ASCII words: 'Prüfzeit' -> 'pruefzeit', 'Traverse abs.' -> 'traverse abs'."""
    text = text.casefold().replace("ä", "ae").replace("ö", "oe").replace("ü", "ue")
    text = unicodedata.normalize("NFKD", text.replace("ß", "ss"))
    return " ".join(re.sub(r"[^a-z0-9]+", " ", text.encode("ascii", "ignore").decode()).split())


def _decode(data: bytes) -> list[str]:
    """Lines of text: UTF-8 (BOM or not), UTF-16 with its BOM, else Latin-1; doubly encoded
    UTF-8 lines repaired."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 (Excel's "Unicode text")
        with contextlib.suppress(UnicodeDecodeError):
            data = data.decode("utf-16").encode("utf-8")
    try:
        text, utf8 = data.decode("utf-8-sig"), True
    except UnicodeDecodeError:
        text, utf8 = data.decode("latin-1"), False
    lines = re.split(r"\r\n|\r|\n", text.replace("\x00", " "))
    for i, line in enumerate(lines if utf8 else ()):
        with contextlib.suppress(UnicodeError):  # not mojibake after all: keep it as read
            lines[i] = line.encode("latin-1").decode("utf-8") if _MOJIBAKE.search(line) else line
    return lines


def _cells(line: str, delimiter: str) -> list[str]:
    return [c.strip().strip('"').strip() for c in line.split(delimiter)]


def _unit(text: str) -> str:
    return text.strip().strip("[]()").strip()


def _find_table(lines: list[str]) -> tuple[str, int, int]:
    """(delimiter, first, end) of the longest run of numeric rows of equal width."""
    best = (0, 0, "\t", 0, 0)  # rows, numeric columns, delimiter, first, end
    for d in _DELIMITERS:
        # Possessive quantifiers: a line of thousands of tabs must not backtrack exponentially.
        space = rf"[^\S{re.escape(d)}]*+"
        cell = rf"{space}(?:{_NUMBER.format('.' if d == ',' else '.,')})?+{space}"
        row = re.compile(rf"{cell}(?:{re.escape(d)}{cell})*+")
        ok = [_DIGIT.search(s) is not None and row.fullmatch(s) is not None for s in lines]
        i = 0
        for (good, _), run in itertools.groupby(
            (o, s.count(d)) for o, s in zip(ok, lines, strict=True)
        ):
            j = i + len(list(run))
            n_num = sum(c != "" for c in _cells(lines[i], d)) if good else 0
            if n_num >= 2 and (j - i, n_num) > best[:2]:
                best = (j - i, n_num, d, i, j)
            i = j
    if best[0] == 0:
        raise ValueError("no table of numbers found (expected rows of two or more numbers")
    return best[2], best[3], best[4]


def _is_number(cell: str, marks: str = ".,") -> bool:
    return re.fullmatch(_NUMBER.format(marks), cell) is not None


def _share(cells: list[str], test: Callable[[str], bool]) -> float:
    full = [c for c in cells if c]
    return sum(map(test, full)) / len(full) if full else 0.0


def _names_units(lines: list[str], d: str, first: int, width: int) -> tuple[list, list, int]:
    """Column names, units, and the first line above the table that is not names or units."""
    blank = [""] * (width + 1)

    def row(k: int) -> list[str] | None:
        cells = _cells(lines[k], d) if k >= 0 and lines[k].count(d) == width else []
        return cells if any(cells) else None

    top, names, units = first, row(first - 1), blank
    if names is not None:
        top = first - 1
        if _share(names, lambda c: _unit(c) in _KNOWN_UNITS) >= 0.5:
            units, names = names, row(first - 2)
            top = first - 2 if names is not None else top
    names = list(names or blank)
    for i, name in enumerate(names):
        m = re.fullmatch(r"(.*?)\s*[\[(]([^\[\]()]*)[\])]", name)
        if m and not units[i]:
            names[i], units[i] = m.group(1), m.group(2)
    return names, [_unit(u) for u in units], top


def _factor(unit: str, table: dict[str, float]) -> float | None:
    if unit in table:
        return table[unit]
    hits = [f for u, f in table.items() if u.casefold() == unit.casefold()]
    return hits[0] if len(hits) == 1 else None  # 'mn' could be mN or MN: refuse to guess


def _header(lines: list[str], d: str) -> tuple[dict[str, str], dict[str, object]]:
    header: dict[str, str] = {}
    metadata: dict[str, object] = {}
    for line in lines:
        cells = [c for c in _cells(line, d) if c]
        if len(cells) == 1:  # e.g. "Probe;AWA_3;INSTRON 8852" above a tab-separated table
            cells = max(([c for c in _cells(line, o) if c] for o in "\t;"), key=len)
        if len(cells) < 2 or cells[0].rstrip(" :") in header:
            continue
        key, value, unit = cells[0].rstrip(" :"), cells[1], (cells[2:] or [""])[0]
        header[key] = " ".join(cells[1:])
        for name, pattern, table in _METADATA:
            if name in metadata or not re.fullmatch(pattern, _norm(key)):
                continue
            if table is None:
                metadata[name] = value
            elif _is_number(value) and (factor := _factor(_unit(unit), table)) is not None:
                metadata[name] = float(value.replace(",", ".")) * factor
    return header, metadata


def _pick(
    role: str, names: list[str | None], taken: set[int], want: str | int | None
) -> int | None:
    """Index of the column for ``role``: the one asked for, else the best synonym."""
    if isinstance(want, int) and not isinstance(want, bool):
        return want if 0 <= want < len(names) and names[want] is not None else None
    known = [(i, n, _norm(n)) for i, n in enumerate(names) if n is not None]
    if want is not None:
        exact = [i for i, n, _ in known if n == want]
        return (exact or [i for i, _, m in known if m == _norm(want)] or [None])[0]
    free = [(i, m) for i, _, m in known if i not in taken and not _NOT_MEASURED.fullmatch(m)]
    hits = [i for pattern in _ROLE_PATTERNS[role] for i, m in free if re.fullmatch(pattern, m)]
    return hits[0] if hits else None


def _refuse_a_break(
    path: Path, lines: list[str], d: str, width: int, first: int, end: int
) -> None:
    """A line (a ragged row, NUL bytes) between the table and more of its rows would cut it
    in two, leaving the names or half the rows behind: name that line instead."""

    def table_row(k: int) -> bool:
        cells = _cells(lines[k], d) if 0 <= k < len(lines) else []
        return lines[k].count(d) == width and _share(cells, _is_number) > 0.5 if cells else False

    for k, beyond in ((first - 1, first - 2), (end, end + 1)):
        if 0 <= k < len(lines) and lines[k].strip() and table_row(beyond):
            msg = (
                f"{path.name}: line {k + 1} breaks the table ({lines[k].count(d) + 1} fields, "
                f"the rows around it have {width + 1}, or text among its numbers); fix or "
                "delete that line"
            )
            raise MachineError(msg, path)


def _read_table(path: Path) -> tuple[list[str | None], list[str], np.ndarray, list[str], str]:
    """Column names (None: an empty field on every line), units, values, header lines, delim."""
    try:
        lines = _decode(path.read_bytes())
    except OSError as exc:
        msg = f"{path.name}: cannot read ({exc.strerror or exc}); check the path"
        raise MachineError(msg, path) from exc
    if not any(s.strip() for s in lines):
        raise MachineError(f"{path.name}: empty file; export the test data again", path)
    try:
        d, first, end = _find_table(lines)
    except ValueError as exc:
        msg = f"{path.name}: unknown layout: {exc} separated by tab, ';' or ','); export as CSV"
        raise MachineError(msg, path) from None
    width = lines[first].count(d)
    # Rows that are mostly numbers belong to the table, so a bad cell is reported, not skipped.
    numeric = [_share(_cells(s, d), _is_number) > 0.5 for s in lines[:first]]
    while first and lines[first - 1].count(d) == width and numeric[first - 1]:
        first -= 1
    while end < len(lines) and lines[end].count(d) == width and any(_cells(lines[end], d)):
        end += 1
    _refuse_a_break(path, lines, d, width, first, end)
    names, units, top = _names_units(lines, d, first, width)
    rows = [_cells(s, d) for s in lines[first:end]]
    marks = "." if d == "," else ("," if "".join(lines[first:end]).count(",") else ".")
    for r, cells in enumerate(rows):
        for c, cell in enumerate(cells):
            if cell and not _is_number(cell, marks):
                where = f"line {first + r + 1}, column {names[c] or c + 1!r}: {cell[:40]!r}"
                msg = f"{path.name}: {where} is not a number (decimal mark {marks!r}); fix it"
                raise MachineError(msg, path)
    table = np.array([[c.replace(",", ".") or "nan" for c in cells] for cells in rows], float)
    kept: list[str | None] = []
    for c, name in enumerate(names):  # None: an empty field on every line (a leading ';')
        name = None if not name and np.isnan(table[:, c]).all() else name or f"column {c + 1}"
        kept.append(f"{name} ({c + 1})" if name is not None and name in kept else name)
    return kept, units, table, lines[:top], d


def read_machine_log(
    path: str | os.PathLike[str],
    *,
    time: str | int | None = None,
    force: str | int | None = None,
    crosshead: str | int | None = None,
    columns: Mapping[str, str | int] | None = None,
    units: Mapping[str, str] | None = None,
    segment: str | None = None,
) -> MachineLog:
    """Read a testing-machine export (any of the layouts in the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The exported file (text, CSV or spreadsheet, as the module docstring lists).
    time, force, crosshead : str or int, optional
        The source column of each channel, by name (exact, or after normalising case, accents
        and punctuation) or 0-based field index; found by name synonyms when not given.
    columns : mapping, optional
        The same as a mapping, keys ``time``/``force``/``crosshead`` (or ``time_s``...).
    units : mapping, optional
        Units by role (``{"force": "kN"}``), overriding those of the file.
    segment : {None, 'first', 'last', 'unchecked'}
        Where the time runs backwards: refuse (None), keep the rows before the first reset
        or after the last one (``--log-segment``), or keep every row unchecked (a file read
        for its layout, never synchronised).

    Returns
    -------
    MachineLog

    Raises
    ------
    MachineError
        Unreadable or empty file, no table, text in a numeric cell, a missing channel or an
        unknown unit; the message names the file and what to do.
    """
    path = Path(path)
    want: dict[str, str | int | None] = {"time": time, "force": force, "crosshead": crosshead}
    for key, value in (columns or {}).items():
        want[_ROLE_KEYS.get(key, key)] = value
    if bad := sorted(set(want) - set(_ROLE_UNITS)):
        raise MachineError(f"{path.name}: unknown channel {bad[0]!r}; use time, force, crosshead")
    names, col_units, table, header_lines, d = _read_table(path)
    listing = ", ".join(n for n in names if n is not None)[:300]
    chosen: dict[str, int] = {}
    out: dict[str, np.ndarray] = {}
    for role, (si, known) in _ROLE_UNITS.items():
        i = _pick(role, names, set(chosen.values()), want[role])
        # The remedies name the command line's way first (its flag, a project's field of
        # the same name), then the keyword of this function.
        if i is None:
            what = f"column {want[role]!r}" if want[role] is not None else f"{role} column"
            msg = (
                f"{path.name}: no {what} (columns: {listing}); name the time, force and "
                "crosshead columns by name or 0-based index with --log-columns "
                f"TIME,FORCE,CROSSHEAD (a project's rig.log_columns; Python: {role}=...)"
            )
            raise MachineError(msg, path)
        unit = (units or {}).get(role, col_units[i]) or si
        if (factor := _factor(unit, known)) is None:
            # No flag gives units: the command line reads them from the file alone.
            msg = (
                f"{path.name}: {role} column {names[i]!r} is in {unit!r}, not one of "
                f"{', '.join(known)}, and the command line cannot convert it: put the right "
                f"one of these units in the file's header, or convert the column to {si} "
                f"(Python: units={{{role!r}: ...}})"
            )
            raise MachineError(msg, path)
        chosen[role], out[role] = i, table[:, i] * factor
        if not np.isfinite(out[role]).any():  # an empty column: nothing to interpolate
            msg = f"{path.name}: {role} column {names[i]!r} holds no numbers; export it again"
            raise MachineError(f"{msg}, or name another column with --log-columns", path)
    header, metadata = _header(header_lines, d)
    if segment != "unchecked":
        rows = _time_ordered(path, names, table, chosen, want, segment)
        table, out = table[rows], {role: values[rows] for role, values in out.items()}
    kept = [(i, n) for i, n in enumerate(names) if n is not None]
    return MachineLog(
        time_s=out["time"],
        force_n=out["force"],
        crosshead_mm=out["crosshead"],
        channels={n: table[:, i] for i, n in kept if i not in chosen.values()},
        units={n: col_units[i] for i, n in kept},
        metadata=metadata,
        header=header,
        source=path,
        columns={f"{r}_{_ROLE_UNITS[r][0].lower()}": str(names[i]) for r, i in chosen.items()},
    )


_SEGMENTS = (None, "first", "last", "unchecked")


def _time_ordered(
    path: Path,
    names: list[str | None],
    table: np.ndarray,
    chosen: dict[str, int],
    want: Mapping[str, str | int | None],
    segment: str | None,
) -> slice:
    """The rows to keep: all, or the first or last run of rising time (``segment``).

    Raises :class:`MachineError` for a time that runs backwards (``segment`` None), a
    repeated time with other force or crosshead, or a channel whose name two columns share
    with other values (the first would be taken silently).
    """
    if segment not in _SEGMENTS:
        raise MachineError(f"{path.name}: log segment {segment!r}: use first or last", path)
    for role, i in chosen.items():
        if isinstance(want[role], int) and not isinstance(want[role], bool):
            continue  # named by index: no doubt which column
        base = re.sub(r" \(\d+\)$", "", str(names[i]))
        # The reader renames a repeated name "name (field)": the twins of the chosen one.
        twins = [j for j, n in enumerate(names) if n and re.sub(r" \(\d+\)$", "", n) == base]
        other = [j for j in twins if not np.array_equal(table[:, j], table[:, i], True)]
        if other:
            msg = (
                f"{path.name}: {len(twins)} columns are named {base!r} (fields "
                f"{', '.join(str(j + 1) for j in twins)}) with different values; name the "
                f"{role} column by 0-based index with --log-columns TIME,FORCE,CROSSHEAD"
            )
            raise MachineError(msg, path)
    t = table[:, chosen["time"]]
    finite = np.flatnonzero(np.isfinite(t))
    back = finite[1:][np.diff(t[finite]) < 0]  # rows whose time is below the row before
    rows = slice(None)
    if len(back) and segment is None:
        r = int(back[0])
        before = t[finite[finite < r][-1]]
        msg = (
            f"{path.name}: time column {names[chosen['time']]!r} runs backwards at data row "
            f"{r + 1} ({t[r]:g} s after {before:g} s): two runs in one file? Keep one with "
            "--log-segment first or --log-segment last, or export the test alone"
        )
        raise MachineError(msg, path)
    if len(back):
        rows = slice(None, int(back[0])) if segment == "first" else slice(int(back[-1]), None)
    t, kept = t[rows], table[rows]
    finite = np.flatnonzero(np.isfinite(t))
    same = finite[1:][np.diff(t[finite]) == 0]
    start = 0 if rows.start is None else rows.start
    for r in same:
        prev = finite[finite < r][-1]
        for role in ("force", "crosshead"):
            a, b = kept[prev, chosen[role]], kept[r, chosen[role]]
            if a != b and not (np.isnan(a) and np.isnan(b)):
                msg = (
                    f"{path.name}: data rows {start + prev + 1} and {start + r + 1} have the "
                    f"same time {t[r]:g} s but {role} {a:g} and {b:g} in column "
                    f"{names[chosen[role]]!r}; export the log again, or remove one of them"
                )
                raise MachineError(msg, path)
    return rows
