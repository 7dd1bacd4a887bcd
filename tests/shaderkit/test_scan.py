"""The fast whole-text scanner agrees with the exact line scanner on every input it accepts."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit.errors import PreprocessError
from shaderkit.source import _scan_fast, _scan_lines

PIECES = ["#include \"a.glsl\"", "#if A", "#endif", "#define X 1", "  # pragma once", "float x;",
          "/*", "*/", "// c", "/* c */", "#", "\t#else", "", " ", "x /* y", "*/ #define Z", "/**/",
          "/*/", "#ifndef G", "#define G"]


@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.lists(st.sampled_from(PIECES), max_size=14), st.booleans())
def test_fast_scan_equals_line_scan(parts, trailing_newline):
    text = "\n".join(parts) + ("\n" if trailing_newline else "")
    outcomes = []
    for scanner in (_scan_lines, _scan_fast):
        try:
            outcomes.append(scanner(text, "f.glsl"))
        except PreprocessError as err:
            outcomes.append(str(err))
    slow, fast = outcomes
    if fast is None:
        return  # the fast scan declined: the line scan is used
    if isinstance(slow, str) or isinstance(fast, str):
        assert slow == fast
        return
    assert fast.items == slow.items and fast.lines == slow.lines
    assert (fast.guard, fast.pragma_once) == (slow.guard, slow.pragma_once)
