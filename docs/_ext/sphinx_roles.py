"""Griffe extension: the docstrings' Sphinx roles as links of the generated API reference.

The engine's docstrings cross-reference with Sphinx roles (``:func:`detect_dots```,
``:class:`~.track.Tracker```), which mkdocstrings shows as raw text. Each role becomes a
link to the public name it means (the name in a documented subpackage's ``__all__``,
found by its last dotted part, or a public method or attribute of such a class); a
target that is not public (a private helper, a constant outside ``__all__``, another
library) becomes plain code. An attribute without a docstring takes its ``#:`` comment
lines (Sphinx's convention, which the engine's constants use) as one.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ENGINE = "napari_paperstrain.engine"
DOCUMENTED = ["", ".io", ".detect", ".grid", ".track", ".geometry", ".strain", ".rig", ".synth"]
_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|exc|obj|const):`([^`]+)`")


def _public(engine: griffe.Module) -> dict[str, str]:
    """Last name -> full public path of every name the API pages render."""
    found: dict[str, str] = {}
    for sub in reversed(DOCUMENTED):  # the subpackage's path wins over the engine's re-export
        module = engine if not sub else engine[sub[1:]]
        found[sub[1:] or "engine"] = module.path
        for name in module.exports or []:
            found.setdefault(name, f"{module.path}.{name}")
    return found


def _member(engine: griffe.Module, path: str, name: str) -> str | None:
    """``path.name`` when it is a public function or class the pages render."""
    try:
        child = engine.modules_collection[path].members[name]
    except KeyError:
        return None
    if name.startswith("_") or not (child.is_function or child.is_class):
        return None
    return f"{path}.{name}"


def _target(parts: list[str], public: dict[str, str], engine: griffe.Module) -> str | None:
    """The rendered object ``parts`` names, anchored at its first public part."""
    for i, part in enumerate(parts):
        if part not in public:
            continue
        path = public[part]
        for name in parts[i + 1 :]:  # what follows must be a member, else stop at the object
            deeper = _member(engine, path, name)
            if deeper is None:
                break
            path = deeper
        return path
    return None


def _link(target: str, public: dict[str, str], engine: griffe.Module, owner: str = "") -> str:
    """A role's target as a cross-reference, or plain code when it is not public."""
    parts = target.lstrip("~").lstrip(".").split(".")
    shown = parts[-1] if target.startswith("~") else ".".join(parts)
    full = ".".join(parts)
    if full in public.values():
        return f"[`{shown}`][{full}]"
    # ``:meth:`step``` in a class's docstring (or one of its methods') means its own member.
    if owner in public and parts[0] not in public and _member(engine, public[owner], parts[0]):
        parts = [owner, *parts]
    path = _target(parts, public, engine)
    return f"`{shown}`" if path is None else f"[`{shown}`][{path}]"


def _comment_docstring(obj: griffe.Object) -> None:
    """Give an undocumented attribute the ``#:`` comment lines right above it."""
    if not obj.is_attribute or obj.docstring is not None or not obj.lineno:
        return
    try:
        lines = obj.lines_collection[obj.filepath]
    except (KeyError, TypeError):
        return
    found, i = [], obj.lineno - 2
    while i >= 0 and lines[i].strip().startswith("#:"):
        found.insert(0, lines[i].strip()[2:].strip())
        i -= 1
    if found:
        obj.docstring = griffe.Docstring("\n".join(found), lineno=i + 2, parent=obj)


class SphinxRoles(griffe.Extension):
    """Rewrite the Sphinx roles of every engine docstring once the package is loaded."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        """Rewrite the roles in the docstrings of ``pkg``'s engine."""
        if pkg.path != ENGINE.split(".")[0]:
            return
        engine = pkg["engine"]
        public = _public(engine)

        def walk(obj: griffe.Object, owner: str) -> None:
            if obj.is_class:
                owner = obj.name
            _comment_docstring(obj)
            if obj.docstring is not None:
                obj.docstring.value = _ROLE.sub(
                    lambda m: _link(m.group(1), public, engine, owner), obj.docstring.value
                )
            for member in obj.members.values():
                if not member.is_alias:
                    walk(member, owner)

        walk(engine, "")
