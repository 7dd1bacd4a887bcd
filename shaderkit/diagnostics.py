"""Driver logs -> ``Diagnostic`` entries -> original ``path:line:col``, and their printers.

::

    log text --parse_log--> [Diagnostic(output_line, output_column)] --remap(unit)-->
        [Diagnostic(path, line, column, included_from)] --format_text/json/github--> text

Mesa's columns count positions in its own preprocessed line (whitespace runs and comments
collapsed to one space, macros expanded, ``\\`` continuations and lines that follow a
multi-line comment joined), so ``remap`` rebuilds that line to map the column back, then
snaps to the token the message names (``mesa_columns.py``).  Other drivers give no column: the named token's
first position in the line is used when it is there.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, replace

from .errors import UsageError
from .mesa_columns import LineModel, mask, mesa_position, occurrences
from .paths import display_path


@dataclass
class Diagnostic:
    severity: str                        # "error", "warning" or "note"
    message: str
    output_line: int | None = None       # line as the driver reported it (None: program level)
    output_column: int | None = None     # 1-based column as reported, in the driver's text
    source_string: int | None = None
    stage: str | None = None
    raw: str = ""
    vendor: str | None = None
    code: str | None = None              # vendor error code: "C1008", "#132"
    reported_file: str | None = None     # file name the log gave instead of a source string
    # filled by remap:
    path: str | None = None
    line: int | None = None
    column: int | None = None            # 1-based, in the original file
    included_from: tuple[tuple[str, int], ...] = ()
    injected: str | None = None
    source_text: str | None = None       # the line to show under the message
    variants: tuple[str, ...] = ()       # check --variants: every variant sharing the program

    def to_json(self) -> dict:
        obj = asdict(self)
        obj["included_from"] = [list(p) for p in self.included_from]
        obj["variants"] = list(self.variants)
        return obj

    @classmethod
    def from_json(cls, obj: dict) -> Diagnostic:
        """Inverse of ``to_json`` (the check cache); unknown keys are an error."""
        obj = dict(obj)
        obj["included_from"] = tuple((p, n) for p, n in obj.get("included_from", ()))
        obj["variants"] = tuple(obj.get("variants", ()))
        return cls(**obj)


# -- parsing ----------------------------------------------------------------------------
_MESA = re.compile(r"(\d+):(\d+)\((\d+)\): (preprocessor error|preprocessor warning|error|warning"
                   r"|note): ?(.*)")
_NVIDIA = re.compile(r"(\d+)\((\d+)\) ?: (fatal error|error|warning|note) ?(C\d+)?: ?(.*)")
_GENERIC = re.compile(r"(ERROR|WARNING|NOTE|INFO): (?:(\d+)|([^:\s][^:]*?)):(\d+):(?:(\d+):)? ?(.*)")
_AMD_CODE = re.compile(r"(error|warning)\((#\d+)\) ?(.*)")
_GLSLC = re.compile(r"([^:\s][^:]*?):(\d+): (error|warning|note): (.*)")
_GLSLC_FILE = re.compile(r"([^:\s][^:]*?): (error|warning|note): (.*)")
_BARE = re.compile(r"(ERROR|WARNING|error|warning|fatal error|note|NOTE|INFO): ?(.*)")
_FILE_ECHO = re.compile(r"[^\s:]+\.(vert|frag|geom|comp|tesc|tese|glsl|mesh|task|rgen|rint|rahit"
                        r"|rchit|rmiss|rcall|hlsl)")
_NEW_ENTRY = re.compile(r"(ERROR|WARNING|NOTE|INFO): ")
_SEVERITY = {"error": "error", "fatal error": "error", "preprocessor error": "error",
             "warning": "warning", "preprocessor warning": "warning", "note": "note", "info": "note"}


def _severity(word: str) -> str:
    return _SEVERITY.get(word.lower(), "error")


def parse_log(text: str, vendor: str | None = None) -> list[Diagnostic]:
    """Every entry of a compile/link log; unknown lines are kept as program-level entries."""
    lines = text.replace("\r\n", "\n").split("\n")
    out: list[Diagnostic] = []
    k = 0
    while k < len(lines):
        raw = lines[k]
        k += 1
        if not raw.strip() or (_FILE_ECHO.fullmatch(raw.strip()) and vendor not in ("mesa", "nvidia")):
            continue
        if raw[0] in " \t" and out and not raw.lstrip().startswith(("ERROR:", "WARNING:")):
            out[-1].message += "\n" + raw.rstrip()    # glslang link details, wrapped lines
            out[-1].raw += "\n" + raw
            continue
        d = _parse_line(raw)
        if d.vendor == "generic" and d.message.startswith("'"):
            # ANGLE quotes a token verbatim, newline included: join until the quote closes
            j = k
            while (not re.match(r"'.*'\s*:", d.message, re.S) and j < len(lines) and j - k < 8
                   and not _NEW_ENTRY.match(lines[j])):
                d.message += "\n" + lines[j]
                j += 1
            if re.match(r"'.*'\s*:", d.message, re.S):
                d.raw = "\n".join([raw, *lines[k:j]])
                d.message = d.message.rstrip()
                k = j
            else:
                d.message = _parse_line(raw).message
        if d.vendor == "mesa" and out and d.message.startswith("   ") and (
                out[-1].message.endswith("candidates are:") or out[-1].severity == "note"):
            d.severity = "note"                       # Mesa's overload candidate list
        d.message = d.message.strip()
        if vendor is not None:
            d.vendor = vendor
        out.append(d)
    return out


def _parse_line(raw: str) -> Diagnostic:
    line = raw.rstrip()
    if m := _MESA.match(line):
        return Diagnostic(_severity(m[4]), m[5], int(m[2]), int(m[3]), int(m[1]), raw=raw, vendor="mesa")
    if m := _NVIDIA.match(line):
        return Diagnostic(_severity(m[3]), m[5], int(m[2]), None, int(m[1]), raw=raw, vendor="nvidia",
                          code=m[4])
    if m := _GENERIC.match(line):
        d = Diagnostic(_severity(m[1]), m[6], int(m[4]), int(m[5]) if m[5] else None,
                       int(m[2]) if m[2] else None, raw=raw, vendor="generic", reported_file=m[3])
        if c := _AMD_CODE.match(d.message):
            d.message, d.code, d.vendor = c[3], c[2], "amd-legacy"
        return d
    if m := _GLSLC.match(line):
        return Diagnostic(_severity(m[3]), m[4], int(m[2]), raw=raw, vendor="glslc", reported_file=m[1])
    if m := _BARE.match(line):
        d = Diagnostic(_severity(m[1]), m[2], raw=raw, vendor="mesa" if m[1].islower() else "generic")
        if c := _AMD_CODE.match(d.message):
            d.message, d.code, d.vendor = c[3], c[2], "amd-legacy"
        return d
    if m := _GLSLC_FILE.match(line):
        return Diagnostic(_severity(m[2]), m[3], raw=raw, vendor="glslc",
                          reported_file=None if m[1] == "glslc" else m[1])
    low = line.lower()  # summaries such as "2 errors generated."
    sev = "error" if "error" in low else "warning" if "warning" in low else "note"
    return Diagnostic(sev, line.strip(), raw=raw)


# -- the token a message names ---------------------------------------------------------------
_TOKEN_PATTERNS = [re.compile(p) for p in (
    r"`([^`']+)'", r"unexpected '([^']+)'", r'"([^"]+)"', r"'([^']+)'",
    r"(?:identifier|variable|function|name): (\w+)\s*$")]


def message_token(message: str) -> str | None:
    """The source token a message is about, or None (``expecting ...`` lists are not it)."""
    if m := re.search(r'at token "([^"]+)"', message):
        return m[1]                                   # NVIDIA names the token after "expecting"
    msg = re.split(r",? expecting ", message, maxsplit=1)[0]
    if m := re.match(r"'([^']*)'\s*:", msg, re.S):
        return m[1] or None                           # glslang style: "'tok' : message"
    for pat in _TOKEN_PATTERNS:
        if m := pat.search(msg):
            return m[1]
    return None


# -- remapping ------------------------------------------------------------------------------
def remap(diags: list[Diagnostic], unit, *, output_lines: bool = False) -> list[Diagnostic]:
    """Copies of ``diags`` with path/line/column/included_from filled in from ``unit``.

    ``output_lines``: the entries' lines already count lines of ``unit.text`` (no ``#line``).
    """
    model = None
    out = []
    for d in diags:
        if output_lines:
            where = d.output_line if d.output_line and unit.origin(d.output_line) else None
        else:
            where = unit.driver_line_to_output(d.output_line, d.source_string) if d.output_line else None
        if where is None:
            out.append(replace(d))
            continue
        model = model or LineModel(unit)
        out_line, out_col = where, d.output_column
        token = message_token(d.message)
        if d.vendor == "mesa" and out_col is not None:
            out_line, out_col = mesa_position(model, where, out_col, token)
        elif out_col is None and token:
            hits = occurrences(token, mask(unit.output_line(where), model.in_comment[where - 1])[0])
            out_col = hits[0] + 1 if hits else None
        origin = unit.origin(out_line)
        if origin is None:
            out.append(replace(d))
            continue
        if origin.path is None:
            text, column = unit.output_line(out_line), None
        else:
            text = unit.source_line(origin.path, origin.line)
            if text is None and origin.column_offset == 0:
                text = unit.output_line(out_line)
            column = max(1, out_col + origin.column_offset) if out_col is not None else None
        out.append(replace(d, path=origin.path, line=origin.line if origin.path else None,
                           column=column, included_from=origin.included_from,
                           injected=origin.injected, source_text=text))
    return out


# -- printing --------------------------------------------------------------------------------
_COLORS = {"error": "\033[1;31m", "warning": "\033[1;35m", "note": "\033[1;36m"}


def location(d: Diagnostic) -> str | None:
    """``path:line:col`` (or a pseudo path for injected lines), None for program-level entries."""
    if d.path is not None:
        return f"{display_path(d.path)}:{d.line}" + (f":{d.column}" if d.column else "")
    if d.injected is not None:
        if d.injected.startswith("define ") and d.source_text:
            m = re.match(r"\s*#\s*define\s+(\w+)\s*(.*)", d.source_text)
            if m:
                return f"<-D {m[1]}={m[2].strip() or 1}>"
        return f"<{d.injected}>"
    if d.output_line is not None:
        return f"<{d.stage or 'output'}>:{d.output_line}" + (
            f":{d.output_column}" if d.output_column else "")
    return None


def format_text(diags: list[Diagnostic], color: bool = False) -> str:
    bold, reset = ("\033[1m", "\033[0m") if color else ("", "")
    out = []
    for d in diags:
        where = location(d)
        sev = f"{_COLORS.get(d.severity, '')}{d.severity}:{reset}" if color else f"{d.severity}:"
        head = f"{bold}{where}:{reset} {sev} " if where else f"{sev} "
        out.append(head + f"{bold}{d.message}{reset}" if color else head + d.message)
        if d.source_text is not None and d.output_line is not None:
            out.append("    " + d.source_text)
            if d.column:
                pad = "".join(c if c == "\t" else " " for c in d.source_text[:d.column - 1])
                out.append("    " + pad + (f"\033[1;32m^{reset}" if color else "^"))
        out.extend(f"    included from {display_path(p)}:{n}" for p, n in d.included_from)
    return "\n".join(out) + ("\n" if out else "")


def format_json(diags: list[Diagnostic]) -> str:
    objs = []
    for d in diags:
        obj = asdict(d)
        obj["included_from"] = [{"path": p, "line": n} for p, n in d.included_from]
        obj["location"] = location(d)
        if d.variants:
            obj["variants"] = list(d.variants)
        else:
            del obj["variants"]      # only check --variants fills it
        objs.append(obj)
    return json.dumps(objs, indent=2)


def _gh_data(text: str) -> str:
    return text.replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")


def _gh_property(text: str) -> str:
    return _gh_data(text).replace(":", "%3A").replace(",", "%2C")


def format_github(diags: list[Diagnostic]) -> str:
    """GitHub Actions workflow commands (``::error file=...,line=...::message``)."""
    kinds = {"error": "error", "warning": "warning", "note": "notice"}
    out = []
    for d in diags:
        props, message = [], d.message
        if d.path is not None:
            props.append(f"file={_gh_property(display_path(d.path))}")
            props.append(f"line={d.line}")
            if d.column:
                props.append(f"col={d.column}")
        elif (where := location(d)) is not None:
            message = f"{where}: {message}"
        for p, n in d.included_from:
            message += f"\n    included from {display_path(p)}:{n}"
        out.append(f"::{kinds.get(d.severity, 'error')}{' ' + ','.join(props) if props else ''}"
                   f"::{_gh_data(message)}")
    return "\n".join(out) + ("\n" if out else "")


def format_diagnostics(diags: list[Diagnostic], fmt: str = "text", color: bool = False) -> str:
    """One entry point for the CLI's ``--format text|json|github``."""
    if fmt == "json":
        return format_json(diags)
    if fmt == "github":
        return format_github(diags)
    if fmt == "text":
        return format_text(diags, color=color)
    raise UsageError(f"unknown diagnostics format {fmt!r} (use text, json or github)")
