"""The marks ``__LINE__`` tracking (line_macros.py) leaves in the walk's macro table, and the one
question about unknown names that both the walk's side and the expansion ask."""

from __future__ import annotations

from .expr import MacroTable

# Marks in the walk's macro table: not identifiers, so no source can name them.  They live in
# the table because everything that saves, restores or replays a walk's state keeps the table:
# a kept group's branches (conditionals.py) and the expansion memo (memo.py), whose recordings
# then read ``SEEN`` as an input.  Presence is what counts (a kept group may leave UNKNOWN).
SEEN = " __LINE__ can be reached through a macro"
KEPT = " __LINE__ is left to the driver"
UNSURE = " __LINE__ numbers depend on undecided macros"
DECLARED = " unknown by request: "   # + a name the caller marked unknown (not left so by a group)


class _Mark:
    def __repr__(self) -> str:
        return "MARK"


MARK = _Mark()


def undecided(walk, name: str) -> bool:
    """Is ``name`` (unknown to the table) unknown because an undecided group changed it, so that
    a walk with the caller's values may give it any definition?  Not for names the caller
    marked unknown (the axes of a residual: each key injects a value, which stays a name) or
    that only the driver knows (``GL_*``, ``__FILE__``, the profile names)."""
    if name.startswith("GL_") or name in _DRIVER_NAMES:
        return False
    return walk.table.lookup(DECLARED + name) is None


_DRIVER_NAMES = frozenset(MacroTable.TARGET_NAMES | {"__FILE__", "__LINE__"})
