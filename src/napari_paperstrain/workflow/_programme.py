"""A paper lab's test programme: specimen sets per direction and their statistics.

A programme file (CSV, :data:`PROGRAMME_COLUMNS`) lists one specimen per row: its saved
project, an id, the direction it was cut in (``MD``, the machine direction, or ``CD``, the
cross direction), its grammage and, optionally, its measured width and thickness, the
conditioning and notes. ISO 1924-2 and TAPPI T494 test ten or more specimens per direction
and report each property's mean, standard deviation and 95 % confidence interval per
direction: :func:`specimen_properties` reads one specimen's properties from its results
folder, :func:`direction_statistics` gives the statistics, :func:`write_programme_tables`
writes ``programme_specimens.csv`` and ``programme_summary.csv``.

The properties (:data:`PROPERTIES`), per PN-EN ISO 1924-2 (its definitions and calculations), with
``F_max`` the maximum force, ``b`` the width, ``g`` the grammage, ``g_n = 9.80665 m/s^2``:

- tensile strength ``S = F_max / b`` (kN/m);
- tensile index ``X = 1000 S / g`` (N m/g);
- stretch at break ``100 * strain at F_max`` (%), from the optical mean strain;
- tensile energy absorption ``TEA = integral(F d strain) / b`` (J/m^2) and TEA index
  ``TEA / g`` (J/g);
- tensile stiffness ``S_b``: the maximum slope of ``F / b`` against strain (kN/m), and
  its index ``S_b / g`` (kN m/g);
- breaking length ``X / g_n`` (km): the length of a strip that would break under its own
  weight (``1000 S / (g_n g)`` m, with ``S`` in N/m and ``g`` in kg/m^2);
- the elastic modulus ``S_b / d`` (MPa) with ``d`` the thickness;
- Poisson's ratio at zero strain (the intercept of the linear fit of nu against strain over
  the fitted frames, the paper's Fig. 6) and its mean over those frames. The paper names
  them after the directions: ``nu_MD-CD`` for a specimen stretched in MD (the contraction
  in CD over the strain in MD), ``nu_CD-MD`` for one stretched in CD.

The values of ``tensile.json`` are taken for the width the programme gives (all are per
width); a specimen analysed without a width (none in its log's header, none given) has
them computed from ``strain.csv``'s force and strain with the programme's width.

The force-derived ones need the machine log: a specimen whose results have no
``tensile.json`` (no log in its project) or whose tensile properties could not be found has
them empty, with the reason in ``force_note``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from napari_paperstrain.engine import TensileError
from napari_paperstrain.engine.io import atomic_write
from napari_paperstrain.engine.rig import tensile_properties

__all__ = [
    "DIRECTIONS",
    "PROGRAMME_COLUMNS",
    "PROPERTIES",
    "SPECIMEN_COLUMNS",
    "SUMMARY_COLUMNS",
    "Programme",
    "ProgrammeError",
    "Property",
    "Specimen",
    "direction_statistics",
    "poisson_name",
    "read_programme",
    "read_strain_csv",
    "specimen_properties",
    "statistics",
    "write_programme_tables",
]

#: Standard acceleration of gravity (m/s^2), for the breaking length.
G_N = 9.80665
DIRECTIONS = ("MD", "CD")
#: The programme file's columns: the first four are required, the others may be empty.
PROGRAMME_COLUMNS = (
    "project",
    "specimen",
    "direction",
    "grammage_g_m2",
    "width_mm",
    "thickness_mm",
    "conditioning",
    "notes",
)
_REQUIRED = PROGRAMME_COLUMNS[:4]


class ProgrammeError(ValueError):
    """A programme file that cannot be used: one line naming file, row, field and the fix."""


@dataclass(frozen=True)
class Property:
    """One reported property: its CSV column, label, unit and whether it needs the force."""

    key: str
    label: str
    unit: str
    force: bool = True


PROPERTIES = (
    Property("tensile_strength_kn_m", "tensile strength", "kN/m"),
    Property("tensile_index_nm_g", "tensile index", "N m/g"),
    Property("stretch_at_break_pct", "stretch at break", "%"),
    Property("tea_j_m2", "tensile energy absorption", "J/m^2"),
    Property("tea_index_j_g", "TEA index", "J/g"),
    Property("tensile_stiffness_kn_m", "tensile stiffness", "kN/m"),
    Property("tensile_stiffness_index_knm_g", "tensile stiffness index", "kN m/g"),
    Property("breaking_length_km", "breaking length", "km"),
    Property("modulus_mpa", "elastic modulus", "MPa"),
    Property("nu0", "Poisson's ratio at zero strain", "", force=False),
    Property("nu_fit", "Poisson's ratio over the fitted frames", "", force=False),
)


@dataclass(frozen=True)
class Specimen:
    """One row of a programme file.

    Attributes
    ----------
    project : Path
        The saved project (absolute; a relative path in the file is from its folder).
    specimen : str
        The specimen's id, unique in the programme.
    direction : {'MD', 'CD'}
    grammage_g_m2 : float
    width_mm, thickness_mm : float or None
        Measured on the specimen; None: the values the project's machine log or rig
        settings gave (``tensile.json``).
    conditioning, notes : str
    row : int
        The line in the file (the header is line 1).
    """

    project: Path
    specimen: str
    direction: str
    grammage_g_m2: float
    width_mm: float | None = None
    thickness_mm: float | None = None
    conditioning: str = ""
    notes: str = ""
    row: int = 0


@dataclass(frozen=True)
class Programme:
    """A programme file read and checked: its path and specimens in file order."""

    path: Path
    specimens: tuple[Specimen, ...] = field(default_factory=tuple)


def poisson_name(direction: str) -> str:
    """The paper's name of a specimen's Poisson's ratio: ``nu_MD-CD`` stretched in MD."""
    return "nu_MD-CD" if direction == "MD" else "nu_CD-MD"


def _number(text: str, where: str, name: str, what: str, optional: bool) -> float | None:
    text = text.strip()
    if not text:
        if optional:
            return None
        raise ProgrammeError(f"{where}, {name}: empty; give {what}")
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ProgrammeError(f"{where}, {name}: {text!r} is not a positive number; give {what}")
    return value


def _specimen(row: dict[str, str], where: str, folder: Path, number: int) -> Specimen:
    what = (
        ("project", "the saved project's path"),
        ("specimen", "the specimen's id"),
        ("direction", "MD or CD"),
    )
    for name, text in what:
        if not (row.get(name) or "").strip():
            raise ProgrammeError(f"{where}, {name}: empty; give {text}")
    direction = row["direction"].strip().upper()
    if direction not in DIRECTIONS:
        raise ProgrammeError(
            f"{where}, direction: {row['direction'].strip()!r} is neither MD nor CD; give MD "
            "(machine direction) or CD (cross direction)"
        )
    project = Path(row["project"].strip())
    project = project if project.is_absolute() else folder / project
    if not project.is_file():
        raise ProgrammeError(
            f"{where}, project: {project} not found; give the saved project's path "
            "(relative to the programme file's folder)"
        )
    return Specimen(
        project=project.absolute(),
        specimen=row["specimen"].strip(),
        direction=direction,
        grammage_g_m2=_number(
            row.get("grammage_g_m2") or "", where, "grammage_g_m2", "the grammage in g/m^2", False
        ),
        width_mm=_number(row.get("width_mm") or "", where, "width_mm", "the width in mm", True),
        thickness_mm=_number(
            row.get("thickness_mm") or "", where, "thickness_mm", "the thickness in mm", True
        ),
        conditioning=(row.get("conditioning") or "").strip(),
        notes=(row.get("notes") or "").strip(),
        row=number,
    )


def _header(names: Sequence[str] | None, path: Path) -> None:
    if not names:
        raise ProgrammeError(
            f"{path}: empty; write a header row {','.join(PROGRAMME_COLUMNS)} and one row "
            "per specimen"
        )
    missing = [c for c in _REQUIRED if c not in names]
    if missing:
        raise ProgrammeError(
            f"{path}, row 1: no column {missing[0]}; the header needs "
            f"{', '.join(_REQUIRED)} (and may have {', '.join(PROGRAMME_COLUMNS[4:])})"
        )
    unknown = [c for c in names if c not in PROGRAMME_COLUMNS]
    if unknown:
        raise ProgrammeError(
            f"{path}, row 1: unknown column {unknown[0]!r}; the columns are "
            f"{', '.join(PROGRAMME_COLUMNS)}"
        )


def read_programme(path: str | Path) -> Programme:
    """Read and check a programme file (CSV, UTF-8, header :data:`PROGRAMME_COLUMNS`).

    Parameters
    ----------
    path : str or Path
        The programme file. Project paths in it are relative to its folder.

    Returns
    -------
    Programme

    Raises
    ------
    ProgrammeError
        One line: the file, the row, the field and what to do (a missing or unknown
        column, an empty or non-positive number, a direction other than MD or CD, a
        project not found, a specimen id or project listed twice, no specimen).
    OSError
        The file cannot be read.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise ProgrammeError(f"{path}: not UTF-8 text; save it as UTF-8 CSV") from None
    reader = csv.DictReader(io.StringIO(text))
    _header(reader.fieldnames, path)
    specimens: list[Specimen] = []
    ids: dict[str, int] = {}
    projects: dict[str, int] = {}
    for row in reader:
        number = reader.line_num  # the file's line: DictReader skips blank lines
        if None in row:  # more cells than the header has columns
            raise ProgrammeError(
                f"{path}, row {number}: {len(reader.fieldnames) + len(row[None])} cells for "
                f"{len(reader.fieldnames)} columns; quote cells holding commas"
            )
        if not any((v or "").strip() for v in row.values() if isinstance(v, str)):
            continue  # a line of empty cells
        s = _specimen(row, f"{path}, row {number}", path.parent, number)
        if s.specimen in ids:
            raise ProgrammeError(
                f"{path}, row {number}, specimen: {s.specimen!r} is also on row "
                f"{ids[s.specimen]}; give each specimen its own id"
            )
        real = os.path.realpath(s.project)  # one file through a link is the same project
        if real in projects:
            raise ProgrammeError(
                f"{path}, row {number}, project: {s.project} is also on row "
                f"{projects[real]}; each specimen has its own project"
            )
        ids[s.specimen], projects[real] = number, number
        specimens.append(s)
    if not specimens:
        raise ProgrammeError(f"{path}: no specimen rows; add one row per specimen")
    return Programme(path.absolute(), tuple(specimens))


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def read_strain_csv(path: str | Path) -> dict[str, np.ndarray]:
    """``strain.csv`` as columns of floats (NaN for empty cells; ``file`` left out)."""
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        names = [n for n in reader.fieldnames or () if n != "file"]
    return {n: np.array([_float(r.get(n)) for r in rows], dtype=np.float64) for n in names}


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None


def _with_programme_width(specimen: Specimen, tensile: dict, strain: dict) -> dict:
    """``tensile.json``'s values; where the analysis had no width and the programme gives
    one, computed from ``strain.csv``'s force and strain as the analysis would have."""
    if tensile.get("tensile_strength_kn_m") is not None or specimen.width_mm is None:
        return tensile
    if "force_n" not in strain or tensile.get("width_mm") is not None:
        return tensile  # the analysis had a width and still failed: its reason stands
    cross = strain.get("crosshead_mm")
    clamp = tensile.get("clamp_length_mm")
    try:
        p = tensile_properties(
            strain["force_n"], strain["mean_strain_y"], specimen.width_mm,
            crosshead_mm=cross if clamp else None, clamp_length_mm=clamp,
        )  # fmt: skip
    except TensileError as exc:
        return tensile | {"error": str(exc)}
    return tensile | asdict(p) | {"width_mm": specimen.width_mm}


def _force_properties(
    specimen: Specimen, tensile: dict | None, strain: dict
) -> tuple[dict[str, float | None], str]:
    """The force-derived properties (ISO 1924-2) and, when they are empty, why."""
    empty = {p.key: None for p in PROPERTIES if p.force}
    if tensile is None:
        return empty, "no machine log in the project: no force, so no tensile properties"
    tensile = _with_programme_width(specimen, tensile, strain)
    if tensile.get("tensile_strength_kn_m") is None:
        return empty, f"no tensile properties: {tensile.get('error') or 'see tensile.json'}"
    # The engine divided by the width it was given; the programme's width, measured on the
    # specimen, wins. Strength, TEA and stiffness are all per width, so they scale by b0 / b.
    b0 = tensile.get("width_mm")
    b = specimen.width_mm or b0
    scale = b0 / b if b0 and b else 1.0
    g = specimen.grammage_g_m2
    d = specimen.thickness_mm or tensile.get("thickness_mm")
    strength = tensile["max_force_n"] / b if b else tensile["tensile_strength_kn_m"]
    tea = tensile["tea_j_m2"] * scale
    stiffness = tensile.get("tensile_stiffness_kn_m")
    stiffness = None if stiffness is None else stiffness * scale
    index = 1000.0 * strength / g
    return {
        "tensile_strength_kn_m": strength,
        "tensile_index_nm_g": index,
        "stretch_at_break_pct": tensile["stretch_at_break_pct"],
        "tea_j_m2": tea,
        "tea_index_j_g": tea / g,
        "tensile_stiffness_kn_m": stiffness,
        "tensile_stiffness_index_knm_g": None if stiffness is None else stiffness / g,
        "breaking_length_km": index / G_N,
        "modulus_mpa": None if stiffness is None or not d else stiffness / d,
    }, ""


def specimen_properties(specimen: Specimen, results: str | Path) -> dict[str, float | str | None]:
    """One specimen's properties (:data:`PROPERTIES`) from its results folder.

    Parameters
    ----------
    specimen : Specimen
    results : str or Path
        The specimen's results folder (``summary.json``, ``strain.csv`` and, with a
        machine log, ``tensile.json``).

    Returns
    -------
    dict
        Every :data:`PROPERTIES` key (None where not measured), ``width_mm`` and
        ``thickness_mm`` as used, and ``force_note``: why the force-derived ones are empty
        ("" when they are not).

    Raises
    ------
    ProgrammeError
        The folder holds no ``summary.json`` or ``strain.csv``.
    """
    results = Path(results)
    summary = _read_json(results / "summary.json")
    if summary is None or not (results / "strain.csv").is_file():
        raise ProgrammeError(
            f"specimen {specimen.specimen}: no results in {results}; run its project "
            "(paperstrain run)"
        )
    tensile = _read_json(results / "tensile.json")
    strain = read_strain_csv(results / "strain.csv")
    values, note = _force_properties(specimen, tensile, strain)
    fit = summary.get("poisson_fit") or {}
    used = strain["used_in_fit"] == 1
    nu = strain["poisson"][used]
    nu = nu[np.isfinite(nu)]
    values["nu0"] = fit.get("nu0")
    values["nu_fit"] = float(nu.mean()) if len(nu) else None
    t = tensile or {}
    return {
        **values,
        "width_mm": specimen.width_mm or t.get("width_mm"),
        "thickness_mm": specimen.thickness_mm or t.get("thickness_mm"),
        "force_note": note,
    }


def statistics(values: Iterable[float | None]) -> dict[str, float | int | None]:
    """Mean, SD, CoV and the 95 % confidence interval of the mean of the given values.

    ``SD`` is the sample standard deviation (n - 1), ``CoV = 100 SD / |mean|`` (%), the
    interval ``mean -+ t(0.975, n - 1) SD / sqrt(n)`` with Student's t (ISO 1924-2's
    test report gives the mean and its confidence interval; ISO 2602 the estimate). None
    values are left out; SD and the interval need two values.

    Parameters
    ----------
    values : iterable of float or None

    Returns
    -------
    dict
        ``n``, ``mean``, ``sd``, ``cov_pct``, ``ci95_low``, ``ci95_high`` (None where
        there are too few values).
    """
    from scipy import stats

    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    n = len(x)
    out: dict[str, float | int | None] = dict.fromkeys(
        ("mean", "sd", "cov_pct", "ci95_low", "ci95_high")
    )
    out["n"] = n
    if n == 0:
        return out
    mean = float(x.mean())
    out["mean"] = mean
    if n < 2:
        return out
    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    out |= {
        "sd": sd,
        "cov_pct": 100.0 * sd / abs(mean) if mean else None,
        "ci95_low": mean - half,
        "ci95_high": mean + half,
    }
    return out


def direction_statistics(rows: Sequence[dict]) -> list[dict]:
    """Per direction (MD then CD, those present) and per property, :func:`statistics`.

    Parameters
    ----------
    rows : sequence of dict
        One per specimen: ``direction`` and the :data:`PROPERTIES` keys; rows with a
        ``status`` other than "ok" are left out.

    Returns
    -------
    list of dict
        The rows of ``programme_summary.csv`` (:data:`SUMMARY_COLUMNS`); Poisson's
        ratios are named as the paper does (``nu0_MD-CD``, ``nu_fit_CD-MD``, ...).
    """
    out = []
    for direction in DIRECTIONS:
        of = [r for r in rows if r["direction"] == direction and r.get("status", "ok") == "ok"]
        if not any(r["direction"] == direction for r in rows):
            continue
        for p in PROPERTIES:
            name = p.key
            if not p.force:
                name = f"{p.key}_{poisson_name(direction)[3:]}"
            out.append(
                {
                    "direction": direction,
                    "property": name,
                    "unit": p.unit,
                    **statistics(r.get(p.key) for r in of),
                }
            )
    return out


#: ``programme_specimens.csv``: the programme's columns, what was used, the properties.
SPECIMEN_COLUMNS = (
    "specimen",
    "direction",
    "project",
    "results",
    "grammage_g_m2",
    "width_mm",
    "thickness_mm",
    "conditioning",
    "notes",
    "status",
    "poisson_name",
    *(p.key for p in PROPERTIES),
    "force_note",
)
#: ``programme_summary.csv``: one row per direction and property.
SUMMARY_COLUMNS = (
    "direction",
    "property",
    "unit",
    "n",
    "mean",
    "sd",
    "cov_pct",
    "ci95_low",
    "ci95_high",
)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _csv(columns: Sequence[str], rows: Iterable[dict]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for r in rows:
        writer.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue().encode()


def write_programme_tables(
    out_dir: str | Path, specimens: Sequence[dict], summary: Sequence[dict]
) -> list[Path]:
    """Write ``programme_specimens.csv`` and ``programme_summary.csv`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Made if missing; each file is written whole (temporary name, then renamed).
    specimens : sequence of dict
        One row per specimen (:data:`SPECIMEN_COLUMNS`).
    summary : sequence of dict
        :func:`direction_statistics`'s rows.

    Returns
    -------
    list of Path
        The two files.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "programme_specimens.csv", out / "programme_summary.csv"]
    atomic_write(paths[0], _csv(SPECIMEN_COLUMNS, specimens))
    atomic_write(paths[1], _csv(SUMMARY_COLUMNS, summary))
    return paths
