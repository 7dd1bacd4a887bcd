"""A Unit's identity from its origin runs, each run's share worked out once for all units.

The variant trees hold hundreds of texts made of the same included files; after an edit they
all change in one run.  ``Unit.canonical_text`` and ``used_identifiers`` are regex passes over
the whole text; here each run's lines are canonicalised once (keyed by the lines themselves)
and the unit's result joined from the pieces.  Equal to the whole-text passes because the
canonical text is line based (tokens joined by one space, line breaks folded), so long as no
comment and no ``\\`` continuation crosses a run's edge: such a run declines, and the unit
keeps the whole-text passes (test_splice.py compares both).
"""

from __future__ import annotations

from .unit import COMMENTS, IDENT, Unit, canonical_tokens, close_used

_UNSAFE = None


class RunPieces:
    """Per-run (canonical text, identifiers, uses ##), shared by every unit of a resolver."""

    def __init__(self, max_entries: int = 100_000):
        self.max_entries = max_entries
        self.pieces: dict[tuple, tuple | None] = {}

    def apply(self, unit: Unit) -> bool:
        """Fill ``unit``'s canonical text and used names from the pieces; False: it declined."""
        if unit.line_positions:
            return False   # its canonical text is the whole text
        lines = unit.lines
        define_at = set(unit.define_lines.values())
        parts = []
        for run in unit.origin_map.runs:
            key = tuple(lines[run.out_start - 1:run.out_start - 1 + run.count])
            piece = self.pieces.get(key, False)
            if piece is False:
                if len(self.pieces) >= self.max_entries:
                    self.pieces.clear()
                piece = self.pieces[key] = _piece(key)
            if piece is _UNSAFE:
                return False
            parts.append((run.out_start, piece))
        names: set[str] = set()
        paste = False
        for start, (_, idents, has_paste) in parts:
            if start not in define_at:
                names |= idents
                paste = paste or has_paste
        used = close_used(names, paste, unit.defines)
        dead = {line for name, line in unit.define_lines.items() if name not in used}
        text = "\n".join(canon for start, (canon, _, _) in parts if canon and start not in dead) + "\n"
        unit.__dict__["used_identifiers"] = used
        unit.__dict__["canonical_text"] = text
        return True


def _piece(lines: tuple) -> tuple | None:
    if any(line.endswith("\\") for line in lines):
        return _UNSAFE
    code = COMMENTS.sub(" ", "\n".join(lines))
    if "/*" in code or "*/" in code:
        return _UNSAFE
    return canonical_tokens(code), frozenset(IDENT.findall(code)), "##" in code
