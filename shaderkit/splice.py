"""The edit path: a flattened Unit brought up to date by splicing an edited file's code lines in.

A code-only edit (the same directives in the same order, the same comment states around them)
cannot change a walk's decisions, so the new flattened text is the old one with that file's
code spans swapped for their new lines, and the origin map the old one with that file's
source lines renumbered.  ``splice_unit`` does exactly that and returns None whenever it cannot
be sure (``__LINE__`` in the file, or a name of a macro that can reach it where one can, a span
emitted in part, a live ``#line`` in the text): the caller then walks the file again.
Property-tested equal to a fresh walk (test_splice.py).
"""

from __future__ import annotations

import bisect

from .origin import OriginMap, Run
from .source import CodeSpan, FileScan, directive_structure, identifiers
from .unit import Unit


def code_only_edit(old: FileScan, new: FileScan, axis_names) -> bool:
    """Same directives and no axis name gained or lost: which axes a stage sees is unchanged."""
    if directive_structure(old) != directive_structure(new):
        return False
    return not (identifiers(old) ^ identifiers(new)) & set(axis_names)


def same_structure(old: FileScan, new: FileScan) -> bool:
    """Would a walk of ``new`` take every decision it took on ``old``?"""
    if len(old.items) != len(new.items) or old.guard != new.guard or old.pragma_once != new.pragma_once:
        return False
    for a, b in zip(old.items, new.items):
        if a.__class__ is not b.__class__ or a.starts_in_comment != b.starts_in_comment \
                or a.ends_in_comment != b.ends_in_comment:
            return False
        if a.__class__ is not CodeSpan and (a.name, a.rest, a.nlines) != (b.name, b.rest, b.nlines):
            return False
    return True


def splice_unit(unit: Unit, path: str, old: FileScan, new: FileScan) -> Unit | None:
    """``unit`` with ``path`` edited from ``old`` to ``new`` (same structure), or None."""
    if old.line_macro_lines or new.line_macro_lines or unit.line_directives:
        return None
    names = unit.line_macros
    if names is not None and (identifiers(old) | identifiers(new)) & names:
        return None    # a use of a macro that may reach __LINE__: written per table (line_macros.py)
    omap = unit.origin_map
    mine = {k for k, inst in enumerate(omap.instances) if inst.path == path}
    if not mine:
        return None
    first_line = [it.start if it.__class__ is CodeSpan else it.line for it in old.items]
    out_lines = unit.lines
    lines: list[str] = []
    runs: list[Run] = []

    def add_source(instance: int, src_start: int, count: int) -> None:   # as OriginMap.add_source
        last = runs[-1] if runs else None
        if (last is not None and last.instance == instance and last.injected is None
                and last.column_offset == 0 and last.src_start + last.count == src_start):
            runs[-1] = Run(last.out_start, last.count + count, instance, last.src_start)
        else:
            runs.append(Run(len(lines) - count + 1, count, instance, src_start))

    for run in omap.runs:
        done = out_lines[run.out_start - 1:run.out_start - 1 + run.count]
        if run.instance not in mine:
            runs.append(run if run.out_start == len(lines) + 1 else run._replace(out_start=len(lines) + 1))
            lines += done
            continue
        k = _item_at(first_line, run.src_start - 1)
        if run.injected is not None or run.column_offset:   # stands for one of its directives
            moved = _moved_line(old, new, k, run.src_start - 1)
            if moved is None:
                return None
            runs.append(Run(len(lines) + 1, run.count, run.instance, moved + 1, run.column_offset, run.injected))
            lines += done
            continue
        pos, end, at = run.src_start - 1, run.src_start - 1 + run.count, 0
        while pos < end:
            a, b = old.items[k], new.items[k]
            if a.__class__ is CodeSpan:
                if pos != a.start or end < a.end:
                    return None            # part of a span: not how a walk emits code
                chunk, start, pos = new.lines[b.start:b.end], b.start, a.end
            else:
                if pos != a.line or end < a.line + a.nlines:
                    return None
                # a directive written out as it stands, or rewritten (#elif -> #if): keep what
                # the walk wrote, its text depends on the unchanged directive only
                same = done[at:at + a.nlines] == old.lines[a.line:a.line + a.nlines]
                chunk = new.lines[b.line:b.line + b.nlines] if same else done[at:at + a.nlines]
                start, pos = b.line, a.line + a.nlines
            at += (a.end - a.start) if a.__class__ is CodeSpan else a.nlines
            if chunk:
                lines += chunk
                add_source(run.instance, start + 1, len(chunk))
            k += 1
    fresh = OriginMap(omap.instances)
    fresh.runs, fresh._starts, fresh.line_count = runs, [r.out_start for r in runs], len(lines)
    files = dict(unit.files)
    files[path] = new.digest
    sources = dict(unit.sources)
    sources[path] = new.lines
    define_lines = {r.injected[3:].split("=", 1)[0]: r.out_start for r in fresh.runs
                    if r.injected and r.injected.startswith("-D ")}
    return Unit(text="\n".join(lines) + "\n", origin_map=fresh, path=unit.path,
                target=unit.target, version=unit.version, es=unit.es, defines=dict(unit.defines),
                files=files, tested=unit.tested, sources=sources, line_directives=(),
                define_lines=define_lines, probes=unit.probes, decided=dict(unit.decided),
                line_macros=unit.line_macros, line_positions=unit.line_positions,
                line_unknown=unit.line_unknown)


def _item_at(first_line: list[int], line0: int) -> int:
    return bisect.bisect_right(first_line, line0) - 1


def _moved_line(old: FileScan, new: FileScan, k: int, line0: int) -> int | None:
    a, b = old.items[k], new.items[k]
    if a.__class__ is CodeSpan:
        return None
    return b.line + (line0 - a.line)
