"""SHA-256 digests of frame files, remembered against what ``stat`` says of each file.

A project's frames are checked by their SHA-256 on every open. Size and mtime alone cannot
tell two frames apart: SD cards (FAT) and zip archives store mtimes to 2 s, so a sequence
shot at 1 frame/s holds frames of one mtime, and uncompressed frames share one size;
swapping two of them keeps both. Hashing a long RAW sequence on every open takes seconds,
so each digest is remembered with the file's device, inode, size, mtime_ns and ctime_ns:
a rename (a swap) changes the inode, and any write changes the ctime, which no tool can set
back, so a file with all five unchanged has the digest remembered.

The cache is one JSON file, ``frame-sha256.json`` in ``$PAPERSTRAIN_CACHE_DIR`` (default
``$XDG_CACHE_HOME/napari-paperstrain``, else ``~/.cache/napari-paperstrain``); a cache that
cannot be read or written only costs the hashing.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from napari_paperstrain.project._schema import file_sha256

__all__ = ["cached_sha256", "save_hash_cache"]

_MAX_ENTRIES = 200_000  # ~40 MB of JSON at most; the oldest entries go first
_cache: dict[str, list] | None = None
_dirty = False


def _cache_file() -> Path:
    root = os.environ.get("PAPERSTRAIN_CACHE_DIR")
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(xdg, "napari-paperstrain")
    return Path(root) / "frame-sha256.json"


def _entries() -> dict[str, list]:
    global _cache
    if _cache is None:
        try:
            data = json.loads(_cache_file().read_text(encoding="utf-8"))
            _cache = data if isinstance(data, dict) else {}
        except (OSError, ValueError):
            _cache = {}
    return _cache


def _key(st: os.stat_result) -> list[int]:
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def cached_sha256(path: Path, st: os.stat_result) -> str:
    """The SHA-256 of ``path``, hashed only when ``st`` differs from when it was last hashed.

    Parameters
    ----------
    path : Path
        The file.
    st : os.stat_result
        Its ``os.stat`` now.

    Returns
    -------
    str
        The hex digest.
    """
    global _dirty
    entries, name, key = _entries(), os.path.abspath(path), _key(st)
    entry = entries.get(name)
    if isinstance(entry, list) and len(entry) == 2 and entry[0] == key:
        if isinstance(entry[1], str) and len(entry[1]) == 64:
            return entry[1]
    digest = file_sha256(path)
    if _key(os.stat(path)) == key:  # not written while it was read
        entries.pop(name, None)
        entries[name] = [key, digest]
        _dirty = True
    return digest


def save_hash_cache() -> None:
    """Write the digests remembered in this process (atomically; failures ignored)."""
    global _dirty
    if not _dirty or _cache is None:
        return
    target = _cache_file()
    items = list(_cache.items())[-_MAX_ENTRIES:]
    with contextlib.suppress(OSError):
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".frame-sha256.", dir=target.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(dict(items), f)
            os.replace(tmp, target)
            _dirty = False
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
