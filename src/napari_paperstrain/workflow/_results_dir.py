"""A results folder written as a whole: no reader ever sees a partial set of result files.

The files are written into a temporary folder beside the target and renamed into place. An
old results folder is renamed aside first, the new one renamed in, then the old one removed:
killed at any moment, this leaves either the old or the new folder under the target name
(or, between the two renames, none: the results are then simply recomputed), plus at most
a hidden leftover that the next write of that target removes. ``done.json``, written last
inside the temporary folder, records what the results were computed from.

Only a folder this program wrote is ever replaced: each holds a marker file,
``.paperstrain``, written with the results. A folder written before the marker counts as
ours when it holds a ``done.json`` of ours (a JSON object listing ``files``) or the whole
standard set (``markers.csv``, ``strain.csv``, ``summary.json``, ``fields.npz``); a folder
holding only some of those names (a user's own ``summary.json`` and ``strain.csv``) is
refused, as is any folder holding other files.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Annotated

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    NonNegativeInt,
    StringConstraints,
    model_validator,
)

from napari_paperstrain.engine.io import atomic_write
from napari_paperstrain.workflow._outputs import OUTPUT_FILES
from napari_paperstrain.workflow._report import REPORT_FILE
from napari_paperstrain.workflow._rig_results import MACHINE_FILES

__all__ = [
    "DONE_FILE",
    "MARKER_FILE",
    "DoneRecord",
    "check_replaceable",
    "check_target",
    "default_mode",
    "mark_results_folder",
    "one_line",
    "read_done",
    "replace_dir",
    "write_done",
]

DONE_FILE = "done.json"
#: The marker file in every results folder this program writes.
MARKER_FILE = ".paperstrain"
_STANDARD = frozenset({"markers.csv", "strain.csv", "summary.json", "fields.npz"})
#: The files of every results folder.
RESULT_FILES = _STANDARD | {DONE_FILE}
#: What a results folder of ours may hold: replacing one holding anything else is refused.
#: The plate and machine files are results too: a project with plates writes them; so are
#: the exports (``--export``), the gauges, the report (``paperstrain report``), which is
#: drawn from them alone, and ``watch``'s live lines.
REPLACEABLE = (
    RESULT_FILES
    | frozenset(MACHINE_FILES)
    | frozenset(OUTPUT_FILES)
    | {REPORT_FILE, "live.csv", MARKER_FILE}
)
_LINE_BREAKS = re.compile(r"[\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029]+")


def one_line(text: str) -> str:
    """``text`` with every line break (as :meth:`str.splitlines` sees them) made a space."""
    return _LINE_BREAKS.sub(" ", str(text)).strip()


def default_mode(folder: bool = False) -> int:
    """The mode a new file (or folder) gets from the umask; mkstemp/mkdtemp give 0o600/0o700."""
    mask = os.umask(0)
    os.umask(mask)
    return (0o777 if folder else 0o666) & ~mask


def _fsync_dir(folder: Path) -> None:
    # A rename is durable only once its folder is synced (POSIX; a no-op on Windows).
    if os.name != "posix":
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _is_leftover(entry: Path, target: Path) -> bool:
    name = entry.name
    return name.startswith(f".{target.name}.") and name.endswith((".tmp", ".old"))


def remove_leftovers(target: Path) -> None:
    """Remove the temporary and old folders a killed write of ``target`` left beside it.

    Assumes one writer per target at a time (two runs of one project at once are not
    supported: each would remove the other's temporary folder).
    """
    if not target.parent.is_dir():
        return
    for entry in target.parent.iterdir():
        if _is_leftover(entry, target) and entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)


def _ours(target: Path, names: set[str]) -> bool:
    """Whether ``target``, holding ``names``, is a results folder this program wrote."""
    if not names or (target / MARKER_FILE).is_file():
        return True
    if _STANDARD <= names:  # the whole set, written before the marker
        return True
    try:
        done = json.loads((target / DONE_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(done, dict) and isinstance(done.get("files"), dict)


def _immutable(path: Path) -> bool:
    st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode) or not st.st_mode & stat.S_IWUSR:
        return False
    return os.stat(path).st_uid == os.getuid() and not os.access(path, os.W_OK)


def check_replaceable(target: Path) -> None:
    """Raise ValueError if ``target`` exists and is not a writable results folder of ours."""
    if not target.exists() and not target.is_symlink():
        return
    if not target.is_dir() or target.is_symlink():
        raise ValueError(f"results folder {target} exists and is not a folder; move it away")
    names = {p.name for p in target.iterdir()}
    others = sorted(names - REPLACEABLE)
    if others:
        raise ValueError(
            f"results folder {target} holds other files ({others[0]}, ...), which replacing "
            "it would delete; choose another output folder"
        )
    # An immutable file (chattr +i) cannot be unlinked: the old folder would be left beside
    # the new one, hidden, for good. access() reports it (EPERM), for root too.
    # (A file merely without write bits can still be unlinked, so it does not count.)
    stuck = sorted(n for n in names if _immutable(target / n))
    if stuck and os.access(target, os.W_OK):
        raise ValueError(
            f"results folder {target} holds {stuck[0]}, which cannot be removed (immutable or "
            f"read-only: lsattr {target / stuck[0]}); make it writable (chmod u+w, chattr -i), "
            "or choose another output folder"
        )
    if not _ours(target, names):
        raise ValueError(
            f"results folder {target} was not written by paperstrain (no {MARKER_FILE} "
            f"file) and holds {', '.join(sorted(names))}, which replacing it would delete; "
            "choose another output folder"
        )
    # Made read-only, the folder is one the user protects; and its files could not be
    # removed after the rename, leaving the old results beside the new. Write bits are
    # read as well as access, which root is always granted.
    if not os.access(target, os.W_OK) or not target.stat().st_mode & 0o222:
        raise ValueError(
            f"results folder {target} is read-only; make it writable (chmod u+w) to replace "
            "its results, or choose another output folder"
        )


def check_target(target: Path) -> None:
    """Raise ValueError unless :func:`replace_dir` can write ``target``: checked up front,
    so that a bad output folder fails before minutes of tracking, not after.

    ``target`` must be replaceable (:func:`check_replaceable`), and its nearest existing
    ancestor a folder this process can write into.
    """
    target = Path(os.path.abspath(target))
    check_replaceable(target)
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"results folder {target}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(
            f"results folder {target}: {parent} is not writable; choose another output folder"
        )


def replace_dir(target: Path, fill: Callable[[Path], None]) -> None:
    """Create ``target`` as a whole: ``fill(folder)`` writes into a temporary folder.

    Raises
    ------
    ValueError
        If ``target`` exists and holds anything but result files (it would be deleted).
    """
    target = Path(os.path.abspath(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    check_replaceable(target)
    remove_leftovers(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    os.chmod(tmp, default_mode(folder=True))
    old = target.with_name(f".{target.name}.{uuid.uuid4().hex[:8]}.old")
    try:
        fill(tmp)
        atomic_write(tmp / MARKER_FILE, _marker_text().encode())
        _fsync_dir(tmp)
        if target.exists():
            os.rename(target, old)
        try:
            os.rename(tmp, target)
        except BaseException:
            if old.exists() and not target.exists():
                os.rename(old, target)  # put the previous results back
            raise
        _fsync_dir(target.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)


def mark_results_folder(folder: Path) -> None:
    """Write the marker that makes ``folder`` a results folder of this program.

    For a folder filled before it is replaced as a whole (``watch`` appends its live lines
    there as the frames come); :func:`replace_dir` writes the marker itself. Call it only
    on a folder :func:`check_target` accepted.

    Parameters
    ----------
    folder : Path
        An existing folder.
    """
    atomic_write(Path(folder) / MARKER_FILE, _marker_text().encode())


def _marker_text() -> str:
    from napari_paperstrain import __version__

    record = {"written_by": "napari-paperstrain", "version": __version__}
    return json.dumps(record) + "\n"


def write_done(folder: Path, record: dict, files: Iterable[Path]) -> None:
    """Write ``done.json``: ``record`` plus the size and SHA-256 of each result file."""
    files = [Path(p) for p in files]
    sizes = {p.name: p.stat().st_size for p in files}
    digests = {p.name: _sha256(p) for p in files}
    text = json.dumps({**record, "files": sizes, "sha256": digests}, indent=2)
    atomic_write(folder / DONE_FILE, text.encode())


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _plain_name(name: str) -> str:
    """A file name inside the results folder: no folder part, nothing above it."""
    if name in ("", ".", "..") or any(c in name for c in "/\\\x00") or len(name) > 255:
        raise ValueError(f"{name[:40]!r} is not a plain file name")
    return name


_Name = Annotated[str, AfterValidator(_plain_name)]
_Digest = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]


class DoneRecord(BaseModel):
    """What ``done.json`` must hold to be read: its result files by plain name (sizes and
    SHA-256), and the run's figures with their types; other keys are kept as they are."""

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)

    files: dict[_Name, NonNegativeInt]
    sha256: dict[_Name, _Digest] = {}
    project_hash: str | None = None
    frames: NonNegativeInt | None = None
    markers: NonNegativeInt | None = None
    nu0: float | None = None
    warnings: list[str] = []

    @model_validator(mode="after")
    def _complete(self) -> DoneRecord:
        missing = sorted(_STANDARD - set(self.files))
        if missing:
            raise ValueError(f"lists no {missing[0]}")
        if not set(self.sha256) <= set(self.files):
            raise ValueError("records the SHA-256 of a file it does not list")
        return self


def _same_file(folder: Path, name: str, size: int) -> bool:
    # lstat: a symlink (to /dev/zero, to a file elsewhere) is never read through.
    st = os.lstat(folder / name)
    return stat.S_ISREG(st.st_mode) and st.st_size == size


def read_done(folder: Path) -> dict | None:
    """``done.json`` of a complete results folder, or None if absent, unreadable, not a
    :class:`DoneRecord` (a name outside the folder, a field of the wrong type), or the files
    it lists are missing, not regular files, of another size or, when it records their
    SHA-256 (older folders record sizes only), of other content. Nothing outside the
    folder is ever read."""
    folder = Path(folder)
    try:
        if not _same_file(folder, DONE_FILE, os.lstat(folder / DONE_FILE).st_size):
            return None
        done = json.loads((folder / DONE_FILE).read_text(encoding="utf-8"))
        record = DoneRecord.model_validate(done)
        if not all(_same_file(folder, n, s) for n, s in record.files.items()):
            return None
        # A file damaged in place (a disk error, an editor saving over it) keeps its size.
        if not all(_sha256(folder / n) == h for n, h in record.sha256.items()):
            return None
    except (OSError, ValueError, RecursionError):  # pydantic's ValidationError is a ValueError
        return None
    return done
