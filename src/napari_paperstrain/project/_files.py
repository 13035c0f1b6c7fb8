"""The files a project lists (frames, the rig section's machine log): are they as saved?"""

from __future__ import annotations

import os
from pathlib import PurePosixPath

from napari_paperstrain.project._hash_cache import cached_sha256, save_hash_cache
from napari_paperstrain.project._schema import Project, ProjectError, file_sha256

__all__ = ["verify_frames"]

PathLike = str | os.PathLike[str]


def verify_frames(
    project: Project, base: PathLike | None = None, *, full_hash: bool = False
) -> list[str]:
    """One message per frame (or machine log) changed since the project was saved.

    Raises
    ------
    ProjectError
        A frame or the rig section's machine log is missing or unreadable.
    """
    where = project.path.name if project.path else "the project"
    files = [
        ("frame", r, p) for r, p in zip(project.frames, project.frame_paths(base), strict=True)
    ]
    if project.rig is not None and (log := project.rig.machine_log) is not None:
        files.append(("machine log", log, project.resolve(log.path, base)))
    changed = []
    try:
        for what, record, path in files:
            _check(what, record, path, where, changed, full_hash)
    finally:
        save_hash_cache()
    return changed


def _check(what: str, record, path, where: str, changed: list[str], full_hash: bool) -> None:
    """Append the message of one listed file changed since the save, if it changed."""
    name = f"{what} {PurePosixPath(record.path).name}"
    try:
        st = path.stat()
        if not path.is_file():
            raise IsADirectoryError
        if st.st_size != record.size:
            why = f"size {record.size} -> {st.st_size} bytes"
        # Always by content: frames from a card or a zip share one 2-s mtime and often one
        # size, so two swapped frames keep both. The digest is remembered against the file's
        # inode, size, mtime and ctime (project/_hash_cache.py): only a file touched is hashed.
        elif (file_sha256(path) if full_hash else cached_sha256(path, st)) != record.sha256:
            why = "content (SHA-256) differs"
        else:
            return
    except FileNotFoundError:
        raise ProjectError(
            f"{name} listed in {where} not found (looked for {path}); move it back "
            "or fix the path in the project"
        ) from None
    except OSError as exc:
        raise ProjectError(
            f"{name} listed in {where} cannot be read ({exc.strerror or 'not a file'}"
            f": {path}); fix the path in the project"
        ) from None
    changed.append(
        f"{name} listed in {where} changed since the project was saved ({why}); "
        "results may not match the annotations: check the file or save the project again"
    )
