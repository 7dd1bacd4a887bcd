"""``__LINE__`` in code, written as the number the source means there, through macros too.

The flattened text moves code (removed lines, injected defines, included files, a source's own
``#line``), so a driver that expands ``__LINE__`` itself counts flattened lines.  Where a code
line can reach ``__LINE__`` -- written in it, or through a macro body, object- or function-like,
through chains, arguments and ``##`` -- the walk expands that macro invocation here, with the
macro table at that point, and writes its expansion with the numbers in::

    #define AT(x) (x + __LINE__)        kept as it is
    const int M = AT(                   const int M = (1 + 9);
    1                                   (empty: the invocation's lines stay lines)
    );                                  ;

Line structure never changes (an invocation over several lines leaves its other lines empty),
and only invocations whose expansion evaluates ``__LINE__`` are rewritten: every other token
stays as written.  The numbers follow glslang (the oracle): ``__LINE__`` from a macro body is
the line the scanner has reached when it is expanded -- the invocation's name for an object-like
macro, its closing parenthesis for a function-like one (an argument is expanded after the whole
call is read) -- while ``__LINE__`` written in an argument is the line it was read on (or the
scanner's line when it is read again, as an argument of a call inside the argument).  Numbers
count from the file's last ``#line N`` (``N`` names the next line from GLSL 330 and in ES,
``N + 1`` below).

Left to the driver, marked so identity keeps every line position (``KEPT``): an invocation we
cannot write out exactly (a self-referencing macro, whose painted name the driver would expand
again; a function-like name that would meet a ``(`` it did not meet in the source; a call cut
by a directive or a ``\\`` continuation; an expansion error; a code span past 50,000 tokens of
expansion, from there on).  Injected ``-D`` values and undecided names stay names, as the
driver expands them the same way; a rewrite that reads a macro an undecided group left unknown
is marked ``UNSURE`` (the residual then resolves keys one by one).  Walks with no macro
reaching ``__LINE__`` pay one set lookup per directive.

This module is the walk's side (which spans and conditionals can reach ``__LINE__``, what a
span's lines become); ``line_marks.py`` holds the marks it leaves in the macro table,
``line_expansion.py`` the expansion, ``line_tokens.py`` the tokens and the writing-out.
"""

from __future__ import annotations

import re

from .expr import UNKNOWN, Macro
from .line_expansion import SpanRewriter
from .line_marks import DECLARED, KEPT, MARK, SEEN, UNSURE, undecided  # noqa: F401 (DECLARED: preprocess.py)
from .source import CodeSpan, FileScan

_IDENTS = re.compile(r"[A-Za-z_]\w*")
_DEFINE_NAME = re.compile(r"\s*([A-Za-z_]\w*)")


def body_reaches_line(body) -> bool:
    """Can a macro with these replacement tokens produce ``__LINE__`` by itself?  ``##`` with
    a piece of the name (``__LI ## NE__``) counts; arguments pasted into it do not."""
    if "__LINE__" in body:
        return True
    return "##" in body and any(t != "##" and t in "__LINE__" for t in body)


# -- the walk's side --------------------------------------------------------------------------
def span_lines(walk, scan: FileScan, instance: int, span: CodeSpan) -> list[str]:
    """The lines the walk writes for ``span``: as they are, or with ``__LINE__`` written in."""
    lines = scan.lines[span.start:span.end]
    defs = walk.table.defs
    direct = scan.line_macro_lines
    has_direct = any(span.start <= k < span.end for k in direct) if direct else False
    if not has_direct and not (SEEN in defs and _may_reach(walk, _span_names(scan, span))):
        return lines
    first, number = walk.line_numbering.get(instance, (0, 1))
    numbers = [number + span.start + k - first for k in range(len(lines))]
    unsure = instance in walk.uncertain_numbering
    if any(line.endswith("\\") for line in lines):
        # a continuation joins lines before tokens: left to the driver, as before (numbers by
        # physical line for __LINE__ written in the code)
        defs[KEPT] = MARK
        if unsure:
            defs[UNSURE] = MARK
        return [_LINE_WORD.sub(str(numbers[k]), text) if "__LINE__" in text else text
                for k, text in enumerate(lines)]
    rewriter = SpanRewriter(walk)
    out = rewriter.rewrite(lines, span.starts_in_comment, numbers)
    if rewriter.declined:
        defs[KEPT] = MARK
    if rewriter.unsure or (unsure and rewriter.evaluated):
        defs[UNSURE] = MARK
    return out


_LINE_WORD = re.compile(r"(?<![\w])__LINE__(?![\w])")


def kept_condition(walk, text: str) -> None:
    """A conditional the driver evaluates: with ``__LINE__`` in reach, positions matter."""
    defs = walk.table.defs
    if "__LINE__" in text or (SEEN in defs and _may_reach(walk, set(_IDENTS.findall(text)))):
        defs[KEPT] = MARK


def defined_names(scans) -> frozenset[str]:
    """Every name a ``#define`` of these scans defines (dead branches too)."""
    names = set()
    for scan in scans:
        for it in scan.items:
            if it.__class__ is not CodeSpan and it.name == "define":
                m = _DEFINE_NAME.match(it.rest)
                if m:
                    names.add(m.group(1))
    return frozenset(names)


def _span_names(scan: FileScan, span: CodeSpan) -> frozenset:
    key = ("__LINE__ names", span.start)
    names = scan.memo.get(key)
    if names is None:
        names = scan.memo[key] = frozenset(_IDENTS.findall("\n".join(scan.lines[span.start:span.end])))
    return names


def _may_reach(walk, names) -> bool:
    """Does any of ``names`` name a macro that can reach ``__LINE__`` now (or one an undecided
    group left unknown, which might)?  Every name is looked up through the table, so the
    expansion memo records what the answer depends on."""
    lookup = walk.table.lookup
    todo = list(names)
    seen = set(todo)
    while todo:
        name = todo.pop()
        m = lookup(name)
        if m is None:
            continue
        if m is UNKNOWN:
            if undecided(walk, name):
                return True
            continue
        if not isinstance(m, Macro):
            continue
        body = m.body
        if "__LINE__" in body or "##" in body:
            return True
        params = m.params or ()
        for tok in body:
            if tok not in seen and tok not in params and (tok[0].isalpha() or tok[0] == "_"):
                seen.add(tok)
                todo.append(tok)
    return False

