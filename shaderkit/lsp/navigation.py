"""Navigation on the sources' text: ``#include`` targets, macro definitions, hover texts.

Plain data in and out (0-based lines and columns, as LSP counts them); ``read`` returns a
file's text (the editor's buffer when open) or None.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from ..variant_sets import ManifestSites

INCLUDE = re.compile(r'^\s*#\s*include\s*(?:"([^"]+)"|<([^>]+)>)')
DEFINE = re.compile(r"^\s*#\s*define\s+([A-Za-z_]\w*)(\([^)]*\))?[ \t]*(.*)$")
WORD = re.compile(r"[A-Za-z_]\w*")
SOURCE_SUFFIXES = (".glsl", ".vert", ".frag", ".geom", ".comp")


@dataclass(frozen=True)
class Place:
    path: str
    line: int          # 0-based
    start: int         # 0-based column
    end: int


@dataclass(frozen=True)
class IncludeRef:
    name: str
    quoted: bool
    line: int
    start: int         # the name's columns (inside the quotes)
    end: int


def includes(text: str) -> list[IncludeRef]:
    out = []
    for n, line in enumerate(text.split("\n")):
        m = INCLUDE.match(line)
        if m:
            g = 1 if m.group(1) is not None else 2
            out.append(IncludeRef(m.group(g), g == 1, n, m.start(g), m.end(g)))
    return out


def resolve_include(ref: IncludeRef, including: str, roots, exists=os.path.isfile) -> str | None:
    """The preprocessor's order: the including file's folder (quoted only), then the roots."""
    bases = ([os.path.dirname(including)] if ref.quoted else []) + list(roots)
    for base in bases:
        cand = os.path.normpath(os.path.join(base, ref.name))
        if exists(cand):
            return os.path.realpath(cand)
    return None


def include_at(text: str, line: int, character: int) -> IncludeRef | None:
    for ref in includes(text):
        if ref.line == line:
            return ref
    return None


def word_at(text: str, line: int, character: int) -> str | None:
    lines = text.split("\n")
    if not 0 <= line < len(lines):
        return None
    for m in WORD.finditer(lines[line]):
        if m.start() <= character <= m.end():
            return m.group()
    return None


def include_closure(path: str, read, roots, limit: int = 500) -> list[str]:
    """``path`` and every file it includes (transitively, every branch), in first-seen order."""
    seen, todo = [], [os.path.realpath(path)]
    while todo and len(seen) < limit:
        p = todo.pop(0)
        if p in seen:
            continue
        seen.append(p)
        text = read(p)
        if text is None:
            continue
        for ref in includes(text):
            target = resolve_include(ref, p, roots)
            if target is not None and target not in seen:
                todo.append(target)
    return seen


def find_defines(name: str, paths, read) -> list[tuple[Place, str]]:
    """``#define name`` lines in ``paths``: (place of the name, its value text)."""
    out = []
    for p in paths:
        text = read(p)
        if text is None or name not in text:
            continue
        for n, line in enumerate(text.split("\n")):
            m = DEFINE.match(line)
            if m and m.group(1) == name:
                value = re.sub(r"\s*//.*$", "", (m.group(2) or "") + (" " if m.group(2) else "") + m.group(3))
                out.append((Place(p, n, m.start(1), m.end(1)), value.strip()))
    return out


def source_files(root: str) -> list[str]:
    out = []
    for dirpath, dirnames, files in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        out += [os.path.realpath(os.path.join(dirpath, f)) for f in sorted(files)
                if f.endswith(SOURCE_SUFFIXES)]
    return out


def axis_place(manifest_path: str, manifest_text: str, name: str) -> Place:
    site = ManifestSites(manifest_path, manifest_text).table(("axes", name))
    lines = manifest_text.splitlines()
    line = (site.line or 1) - 1
    text = lines[line] if 0 <= line < len(lines) else ""
    col = text.find(name)
    return Place(manifest_path, line, max(col, 0), max(col, 0) + len(name) if col >= 0 else len(text))


def definitions(name: str, path: str, read, roots, manifest=None, manifest_text: str = "") -> list[Place]:
    """Where ``name`` is defined: the manifest's ``[axes.NAME]`` (an injected define), then
    ``#define``s in the file's include tree, else anywhere under the roots."""
    places = []
    if manifest is not None and name in manifest.axes:
        places.append(axis_place(manifest.path, manifest_text, name))
    found = find_defines(name, include_closure(path, read, roots), read)
    if not found:
        for root in roots:
            found = find_defines(name, source_files(root), read)
            if found:
                break
    return places + [p for p, _ in found]


def hover_text(name: str, path: str, read, roots, manifest=None) -> str | None:
    """Markdown: an axis's values, default, doc, constraint and its value per variant set and
    toggle; a source macro's ``#define`` lines."""
    parts = []
    if manifest is not None and name in manifest.axes:
        axis = manifest.axes[name]
        parts.append(f"**{name}**: variant axis (injected define), values {list(axis.values)}, "
                     f"default {axis.default}" + (f", targets {list(axis.targets)}" if axis.targets else ""))
        if axis.doc:
            parts.append(axis.doc)
        scenes = manifest.scenes
        if scenes is not None:
            if name in scenes.constraints:
                parts.append(scenes.constraints[name].describe())
            rows = [f"- `{s.qualified}`: {name} = {dict(s.values)[name]}"
                    for s in scenes.sets.values() if name in dict(s.values)]
            if name in scenes.toggles:
                rows.append(f"- toggle: {name} in {list(scenes.toggles[name])}")
            if rows:
                parts.append("Per variant set:\n" + "\n".join(rows))
            else:
                parts.append(f"No variant set or toggle changes it: {name} = {axis.default} in every "
                             "reachable variant")
        users = [p.name for p in manifest.programs.values() if p.axis(name) is not None]
        if users:
            parts.append("Programs: " + ", ".join(users))
    found = find_defines(name, include_closure(path, read, roots), read)
    if found:
        rows = [f"- `#define {name} {value}`".rstrip() + f" ({_rel(p.path, roots)}:{p.line + 1})"
                for p, value in found[:8]]
        parts.append("Defined in the sources:\n" + "\n".join(rows))
    return "\n\n".join(parts) if parts else None


def _rel(path: str, roots) -> str:
    for root in roots:
        if path.startswith(os.path.realpath(root) + os.sep):
            return os.path.relpath(path, root)
    return path
