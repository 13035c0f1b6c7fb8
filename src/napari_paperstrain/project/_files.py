"""The files a project lists (frames, the rig section's machine log): are they as saved?"""

from __future__ import annotations

import os
from pathlib import PurePosixPath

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
    for what, record, path in files:
        name = f"{what} {PurePosixPath(record.path).name}"
        try:
            st = path.stat()
            if not path.is_file():
                raise IsADirectoryError
            if st.st_size != record.size:
                why = f"size {record.size} -> {st.st_size} bytes"
            # Same size and mtime count as unchanged: hashing every frame of a long RAW
            # sequence on each open would take seconds.
            elif (full_hash or st.st_mtime != record.mtime) and (
                file_sha256(path) != record.sha256
            ):
                why = "content (SHA-256) differs"
            else:
                continue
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
    return changed
