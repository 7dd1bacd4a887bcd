"""``Unit``: a flattened source and everything needed to map a driver's line back to the file.

The flattened text carries no ``#line`` of ours: the origin map alone says where each
output line came from, so the mapping is exact whatever a driver does with ``#line`` and
source-string numbers.  ``#line`` directives that the sources themselves contain are kept
(they are GLSL) and honoured by ``locate``.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from functools import cached_property

from .origin import Origin, OriginMap

COMMENTS = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
_CANON_TOKEN = re.compile(r"[A-Za-z_]\w*|\d[\w.]*|\.\d[\w.]*|\n|\S")
_LINE_BREAKS = re.compile(r"\s*\n\s*")
IDENT = re.compile(r"[A-Za-z_]\w*")
_VERSION = re.compile(r"\s*#\s*version\s+(\d+)(?:\s+(es))?")
_LINE = re.compile(r"\s*#\s*line\s+(\d+)(?:\s+(\d+))?\s*$")


def canonical_tokens(code: str) -> str:
    """Comment-free code as tokens one space apart, one logical line each, blank lines folded."""
    return _LINE_BREAKS.sub("\n", " ".join(_CANON_TOKEN.findall(code))).strip("\n ")


def close_used(names: set, paste: bool, defines: dict) -> frozenset[str]:
    """The names a text uses, conservatively: with ``##`` every injected define counts, and so
    does every define a used define's value names (-D USE=OPT_B)."""
    used = set(names)
    if paste:
        used |= set(defines)
    todo = [name for name in defines if name in used]
    while todo:
        for name in IDENT.findall(defines[todo.pop()]):
            if name in defines and name not in used:
                used.add(name)
                todo.append(name)
    return frozenset(used)


def declared_version(text: str) -> tuple[int, bool] | None:
    """(number, ES) of the ``#version`` a text starts with, as a driver reads it; else None."""
    m = _VERSION.match(text)
    return (int(m[1]), bool(m[2]) or m[1] == "100") if m else None


@dataclass(frozen=True)
class LineDirective:
    out_line: int        # output line that holds the #line
    number: int          # its N
    source: int | None   # its source-string number, if given


@dataclass
class Unit:
    text: str
    origin_map: OriginMap
    path: str                                  # canonical path of the top-level file
    target: str | None                         # "gl330", "es300", ... or None (unknown)
    version: int | None                        # effective #version number (None if absent)
    es: bool | None                            # profile is GLSL ES (None: unknown)
    defines: dict[str, str]                    # injected -D defines, in order
    files: dict[str, str]                      # every file read: canonical path -> sha1
    tested: frozenset[str]                     # macro names looked up by conditionals
    sources: dict[str, list[str]] = field(repr=False, default_factory=dict)
    line_directives: tuple[LineDirective, ...] = ()
    define_lines: dict[str, int] = field(default_factory=dict)   # -D name -> output line
    probes: tuple[str, ...] = ()               # include candidates that did not exist
    decided: dict[str, str] = field(default_factory=dict)  # values that decided #ifs, not written
    # __LINE__ through macros (line_macros.py): the names a code edit must not use to splice
    # (None: no macro reaches __LINE__); the driver still evaluates one, so line positions are
    # part of the program; a number depends on a macro an undecided group left unknown
    line_macros: frozenset[str] | None = None
    line_positions: bool = False
    line_unknown: bool = False

    # -- line mapping --------------------------------------------------------------------
    def driver_line_to_output(self, line: int, source: int | None = None) -> int | None:
        """The output line a driver means by ``line``, honouring ``#line`` in the text."""
        if not self.line_directives:
            return line if 1 <= line <= self.origin_map.line_count else None
        modern = self.es or (self.version or 110) >= 330
        # segments: (first output line, number it gets, source string)
        segments = [(1, 1, 0)]
        for d in self.line_directives:
            next_number = d.number if modern else d.number + 1
            segments.append((d.out_line + 1, next_number, d.source if d.source is not None
                             else segments[-1][2]))
        hits = []
        for k, (start, number, src) in enumerate(segments):
            end = segments[k + 1][0] - 1 if k + 1 < len(segments) else self.origin_map.line_count
            out = start + (line - number)
            if start <= out <= end:
                hits.append((src, out))
        if not hits:
            return None
        if source is not None:
            for src, out in hits:
                if src == source:
                    return out
        return hits[0][1]

    def origin(self, out_line: int) -> Origin | None:
        return self.origin_map.origin(out_line)

    def locate(self, line: int, source: int | None = None) -> tuple[str, int]:
        """Map a driver-reported line to (original path, line).

        Injected lines map to a pseudo path such as ``<-D SSAO=1>``, line 0; a line past
        the end of the text maps to (``<unknown>``, 0).
        """
        out = self.driver_line_to_output(line, source)
        origin = self.origin_map.origin(out) if out is not None else None
        if origin is None:
            return ("<unknown>", 0)
        if origin.path is None:
            return (f"<{origin.injected}>", 0)
        return (origin.path, origin.line)

    def output_line(self, out_line: int) -> str:
        lines = self.lines
        return lines[out_line - 1] if 1 <= out_line <= len(lines) else ""

    def source_line(self, path: str, line: int) -> str | None:
        lines = self.sources.get(path)
        if lines is None or not 1 <= line <= len(lines):
            return None
        return lines[line - 1]

    @cached_property
    def lines(self) -> list[str]:
        return self.text.split("\n")[:-1] if self.text.endswith("\n") else self.text.split("\n")

    # -- identity ------------------------------------------------------------------------
    @cached_property
    def used_identifiers(self) -> frozenset[str]:
        """Identifiers the driver will see: in the text, outside comments and injected defines.

        Conservative: with token pasting anywhere every injected define counts, and so does
        every define another used define's value names.  Names that only decided conditionals
        we resolved are not among them: their effect is already in the text, so their define
        line cannot change what the driver compiles.
        """
        skip = set(self.define_lines.values())
        if skip:
            body = "\n".join(l for k, l in enumerate(self.lines, 1) if k not in skip)
        else:
            body = self.text
        body = COMMENTS.sub(" ", body)
        return close_used(set(IDENT.findall(body)), "##" in body, self.defines)

    @cached_property
    def effective_defines(self) -> dict[str, str]:
        """The injected defines the driver can see used (in code, kept #if, macro bodies)."""
        used = self.used_identifiers
        return {k: v for k, v in self.defines.items() if k in used}

    @cached_property
    def canonical_text(self) -> str:
        """Tokens one space apart, one logical line each, no comments, unused defines dropped.

        Two units with equal canonical text compile to the same program; a comment-only
        edit or an unused define does not change it.  Where the driver still evaluates
        ``__LINE__`` (``line_positions``) every line position counts: the text itself.
        """
        if self.line_positions:
            return self.text
        dead = {line for name, line in self.define_lines.items() if name not in self.effective_defines}
        lines = self.lines
        if dead:
            lines = [l for k, l in enumerate(lines, 1) if k not in dead]
        return canonical_tokens(COMMENTS.sub(" ", "\n".join(lines).replace("\\\n", ""))) + "\n"

    @cached_property
    def text_hash(self) -> str:
        """Identity of the exact text (blobs): its origin map is valid for this text only."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    @cached_property
    def canonical_hash(self) -> str:
        return hashlib.sha256(self.canonical_text.encode()).hexdigest()

    def to_origin_json(self, path_map=None) -> dict:
        omap = self.origin_map.relocated(path_map) if path_map else self.origin_map
        obj = omap.to_json_obj()
        obj["defines"] = dict(self.defines)
        obj["target"] = self.target
        if self.line_positions:
            obj["line_positions"] = True
        return obj

    @classmethod
    def from_origin_json(cls, text: str, obj: dict) -> Unit:
        """The inverse of ``to_origin_json`` for ``text``: same hashes, same ``locate``.

        The text is all a reader has of the sources: ``sources`` holds the lines it copied,
        ``files`` is empty.  Raises KeyError/TypeError/ValueError on a malformed ``obj``
        (``shaderkit.bundle`` checks it first and names the problem).
        """
        omap = OriginMap.from_json_obj(obj)
        version, es = declared_version(text) or (None, None)
        lines = text.split("\n")[:-1] if text.endswith("\n") else text.split("\n")
        define_lines, sources = {}, {}
        for run in omap.runs:
            if run.injected and run.injected.startswith("-D ") and run.instance < 0:
                define_lines[run.injected[3:].split("=", 1)[0]] = run.out_start
            elif run.injected is None and run.column_offset == 0 and run.instance >= 0:
                src = sources.setdefault(omap.instances[run.instance].path, [])
                end = run.src_start + run.count - 1
                if len(src) < end:
                    src.extend([""] * (end - len(src)))
                src[run.src_start - 1:end] = lines[run.out_start - 1:run.out_start - 1 + run.count]
        # only #line lines copied from a source are GLSL the driver honours
        directives = tuple(LineDirective(k, int(d[1]), int(d[2]) if d[2] else None)
                           for k, line in enumerate(lines, 1) if (d := _LINE.match(line))
                           and (o := omap.origin(k)) is not None and o.injected is None)
        top = omap.instances[0].path if omap.instances else "<revision text>"
        defines = {str(k): str(v) for k, v in (obj.get("defines") or {}).items()}
        return cls(text, omap, top, obj.get("target"), version, es, defines, {}, frozenset(),
                   sources=sources, line_directives=directives, define_lines=define_lines,
                   line_positions=obj.get("line_positions") is True)

