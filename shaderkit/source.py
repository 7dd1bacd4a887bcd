"""Source files: loading, decoding, and the one-pass line scan the preprocessor works on.

A file is decoded (UTF-8, BOM and CR/CRLF normalised) and scanned once into
``FileScan.items``: runs of code lines and directive lines.  Block comments, ``//``
comments and ``\\`` continuations are honoured by the scan, so a ``#include`` inside a
comment is no directive, and each item knows whether it starts or ends inside a comment.
Scans are cached by (path, mtime, size, inode): a warm preprocess reads and scans nothing.
"""

from __future__ import annotations

import bisect
import hashlib
import os
import re
import stat as stat_mod
from dataclasses import dataclass, field

from .errors import LimitExceededError, PreprocessError, Site, SourceDecodeError, SourceReadError

DEFAULT_MAX_FILE_BYTES = 4 * 1024 * 1024

_DIRECTIVE = re.compile(r"[ \t\f\v]*#[ \t\f\v]*([A-Za-z_]\w*)?")
_COMMENT_MARK = re.compile(r"/[/*]")
LINE_MACRO = re.compile(r"(?<![\w])__LINE__(?![\w])")


@dataclass(frozen=True, slots=True)
class CodeSpan:
    start: int          # first physical line (0-based)
    end: int            # one past the last physical line
    starts_in_comment: bool
    ends_in_comment: bool
    blank: bool         # only whitespace and comments
    nbytes: int


@dataclass(frozen=True, slots=True)
class Directive:
    name: str           # "include", "if", ... ("" for the null directive)
    rest: str           # text after the name, comments replaced by spaces, continuations joined
    line: int           # first physical line (0-based)
    nlines: int         # physical lines it spans (continuations)
    starts_in_comment: bool
    ends_in_comment: bool
    name_column: int    # 0-based column of the name in the first physical line (-1 if unknown)


@dataclass
class FileScan:
    path: str
    lines: list[str]
    items: list
    digest: str
    pragma_once: bool = False
    guard: str | None = None           # macro of a whole-file #ifndef/#define/#endif guard
    memo: dict = field(default_factory=dict, repr=False)  # per-directive parse results

    def site(self, line0: int, column: int | None = None) -> Site:
        return Site(self.path, line0 + 1, column)

    @property
    def line_macro_lines(self) -> tuple[int, ...]:
        """0-based lines that use ``__LINE__`` (the preprocessor writes their numbers in)."""
        found = self.memo.get("__LINE__")
        if found is None:
            found = self.memo["__LINE__"] = tuple(
                k for k, text in enumerate(self.lines) if "__LINE__" in text and LINE_MACRO.search(text))
        return found


def decode_source(data: bytes, path: str) -> str:
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        col = err.start - (data.rfind(b"\n", 0, err.start) + 1) + 1
        raise SourceDecodeError(
            f"not valid UTF-8 (byte 0x{data[err.start]:02x})", Site(path, line, col)) from None
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def _strip_comments(text: str, in_comment: bool) -> tuple[str, bool]:
    """Replace comments by one space each; returns (text, still inside a block comment)."""
    out = []
    pos = 0
    n = len(text)
    if in_comment:
        close = text.find("*/")
        if close < 0:
            return " ", True
        pos = close + 2
        out.append(" ")
    while pos < n:
        m = _COMMENT_MARK.search(text, pos)
        if m is None:
            out.append(text[pos:])
            break
        out.append(text[pos:m.start()])
        if m.group() == "//":
            out.append(" ")
            break
        close = text.find("*/", m.end())
        if close < 0:
            out.append(" ")
            return "".join(out), True
        out.append(" ")
        pos = close + 2
    return "".join(out), False


def _logical_lines(lines: list[str]):
    """Yield (first physical line, physical count, joined text) honouring ``\\`` continuations."""
    i = 0
    n = len(lines)
    while i < n:
        text = lines[i]
        j = i
        if text.endswith("\\"):
            parts = []
            while text.endswith("\\") and j + 1 < n:
                parts.append(text[:-1])
                j += 1
                text = lines[j]
            parts.append(text)
            text = "".join(parts)
        yield i, j - i + 1, text
        i = j + 1


def scan_text(text: str, path: str, digest: str = "") -> FileScan:
    """Scan a decoded file; the fast path handles what real shaders contain, the rest goes slow."""
    return _scan_fast(text, path, digest) or _scan_lines(text, path, digest)


def _scan_lines(text: str, path: str, digest: str = "") -> FileScan:
    """Line by line; exact for every input (continuations, comments before a '#')."""
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # a trailing newline ends the last line; it does not start a new one
    items: list = []
    in_comment = False
    comment_open_line = -1
    span_start = -1
    span_state = False
    span_blank = True
    has_continuations = "\\\n" in text or text.endswith("\\")
    pragma_once = False
    source = _logical_lines(lines) if has_continuations else ((i, 1, t) for i, t in enumerate(lines))

    def close_span(end: int) -> None:
        nonlocal span_start
        if span_start >= 0:
            nbytes = sum(map(len, lines[span_start:end])) + (end - span_start)
            items.append(CodeSpan(span_start, end, span_state, state_after_last, span_blank, nbytes))
            span_start = -1

    state_after_last = False
    source = iter(source)
    for first, count, logical in source:
        start_state = in_comment
        if not in_comment and "/" not in logical:
            stripped = logical
        else:
            was = in_comment
            stripped, in_comment = _strip_comments(logical, in_comment)
            if in_comment and not was:
                comment_open_line = first
        m = _DIRECTIVE.match(stripped)
        if m is None:
            if span_start < 0:
                span_start, span_state, span_blank = first, start_state, True
            if span_blank and stripped.strip():
                span_blank = False
            state_after_last = in_comment
            continue
        close_span(first)
        name = m.group(1) or ""
        rest = stripped[m.end():]
        col = lines[first].find(name) if name and count == 1 else -1
        # A block comment opened on a directive line is one space (C's phase 3, before
        # directives): the directive goes on after the comment ends, on the line that ends it.
        while in_comment:
            nxt = next(source, None)
            if nxt is None:
                break
            more, in_comment = _strip_comments(nxt[2], True)
            rest += more
            count += nxt[1]
        items.append(Directive(name, rest, first, count, start_state, in_comment, col))
        if name == "pragma" and rest.strip() == "once":
            pragma_once = True
        state_after_last = in_comment
    close_span(len(lines))
    if in_comment:
        raise PreprocessError("unterminated /* comment (reaches the end of the file)",
                              Site(path, comment_open_line + 1))
    scan = FileScan(path, lines, items, digest, pragma_once)
    scan.guard = _find_guard(items)
    return scan


_DIRECTIVE_LINE = re.compile(r"^[ \t\f\v]*#", re.M)
_DIRECTIVE_AFTER = re.compile(r"[ \t\f\v]*#")
_ANY_COMMENT = re.compile(r"//[^\n]*|/\*.*?(?:\*/|\Z)", re.S)


def _scan_fast(text: str, path: str, digest: str = "") -> FileScan | None:
    """Whole-text regexes instead of a loop per line; None when the input needs the slow scan."""
    if "\\\n" in text or text.endswith("\\"):
        return None
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    size = len(text)
    cstarts: list[int] = []
    cends: list[int] = []
    if "/" in text:
        for m in _ANY_COMMENT.finditer(text):
            g = m.group()
            if g[1] == "*":
                if len(g) < 4 or not g.endswith("*/"):
                    raise PreprocessError("unterminated /* comment (reaches the end of the file)",
                                          Site(path, text.count("\n", 0, m.start()) + 1))
                if _DIRECTIVE_AFTER.match(text, m.end()):
                    return None  # '/* .. */ #directive': rare, leave it to the exact scan
            cstarts.append(m.start())
            cends.append(m.end())

    def inside(offset: int) -> bool:
        k = bisect.bisect_left(cstarts, offset) - 1
        return k >= 0 and cends[k] > offset

    def blank(a: int, b: int) -> bool:
        k = bisect.bisect_right(cends, a)
        pos = a
        while k < len(cstarts) and cstarts[k] < b:
            if text[pos:cstarts[k]].strip():
                return False
            pos = max(pos, cends[k])
            k += 1
        return not text[pos:b].strip()

    items: list = []
    pragma_once = False
    line = 0            # line index of `offset`
    offset = 0          # start of the first line not yet covered by an item
    for m in _DIRECTIVE_LINE.finditer(text):
        hash_pos = m.end() - 1
        if cstarts and inside(hash_pos):
            continue
        start = m.start()
        dline = line + text.count("\n", offset, start)
        if dline > line:
            nbytes = start - offset
            items.append(CodeSpan(line, dline, inside(offset) if cstarts else False,
                                  inside(start) if cstarts else False, blank(offset, start), nbytes))
        nl = text.find("\n", start)
        end = size if nl < 0 else nl + 1
        raw = lines[dline]
        if "/" in raw:
            stripped, ends_in = _strip_comments(raw, False)
        else:
            stripped, ends_in = raw, False
        if ends_in:
            return None  # a comment from a directive line into the next: the exact scan joins them
        dm = _DIRECTIVE.match(stripped)
        name = dm.group(1) or ""
        rest = stripped[dm.end():]
        items.append(Directive(name, rest, dline, 1, False, ends_in, raw.find(name) if name else -1))
        if name == "pragma" and rest.strip() == "once":
            pragma_once = True
        line, offset = dline + 1, end
    if line < len(lines):
        nbytes = size - offset + (0 if text.endswith("\n") else 1)
        items.append(CodeSpan(line, len(lines), inside(offset) if cstarts else False,
                              inside(size) if cstarts else False, blank(offset, size), nbytes))
    scan = FileScan(path, lines, items, digest, pragma_once)
    scan.guard = _find_guard(items)
    return scan


def _find_guard(items: list) -> str | None:
    """The macro of the include-guard idiom when it wraps the whole file, else None."""
    directives = [(k, it) for k, it in enumerate(items) if isinstance(it, Directive)]
    if len(directives) < 3:
        return None
    (k0, first), (_, second) = directives[0], directives[1]
    if first.name != "ifndef" or second.name != "define":
        return None
    name = first.rest.strip()
    if not re.fullmatch(r"[A-Za-z_]\w*", name) or second.rest.split()[:1] != [name]:
        return None
    if any(not it.blank for it in items[:k0] if isinstance(it, CodeSpan)):
        return None
    depth = 0
    for k, it in directives:
        if it.name in ("if", "ifdef", "ifndef"):
            depth += 1
        elif it.name == "endif":
            depth -= 1
            if depth == 0:
                tail = items[k + 1:]
                ok = all(isinstance(t, CodeSpan) and t.blank for t in tail)
                return name if ok else None
        elif depth == 1 and it.name in ("elif", "else"):
            return None
    return None


class FileSystemLoader:
    """Reads real files; identity is the resolved real path (symlinks followed)."""

    def canonical(self, path: str) -> str:
        return os.path.realpath(path)

    def stat_key(self, path: str):
        try:
            st = os.stat(path)
        except OSError:
            return None
        if stat_mod.S_ISDIR(st.st_mode):
            return "dir"
        return (st.st_mtime_ns, st.st_size, st.st_ino)

    def size(self, key) -> int:
        return key[1]

    def read(self, path: str) -> bytes:
        try:
            with open(path, "rb") as fh:
                return fh.read()
        except OSError as err:
            raise SourceReadError(f"cannot read {path}: {err.strerror}") from None


class MemoryLoader:
    """Files held in memory (revision snapshots, tests): {absolute posix path: bytes or str}."""

    def __init__(self, files: dict):
        self.files = {os.path.normpath(k): (v.encode() if isinstance(v, str) else v)
                      for k, v in files.items()}
        self._keys = {k: (hashlib.sha1(v).hexdigest(), len(v), 0) for k, v in self.files.items()}
        self._dirs = {os.path.dirname(k) for k in self.files}
        for d in list(self._dirs):
            while d and d != os.path.dirname(d):
                d = os.path.dirname(d)
                self._dirs.add(d)

    def canonical(self, path: str) -> str:
        return os.path.normpath(path)

    def stat_key(self, path: str):
        path = os.path.normpath(path)
        key = self._keys.get(path)
        if key is not None:
            return key
        return "dir" if path in self._dirs else None

    def size(self, key) -> int:
        return key[1]

    def read(self, path: str) -> bytes:
        try:
            return self.files[os.path.normpath(path)]
        except KeyError:
            raise SourceReadError(f"cannot read {path}: no such file") from None


class SourceCache:
    """Scans by canonical path, revalidated by the loader's stat key on every use."""

    def __init__(self, loader=None, max_file_bytes: int = DEFAULT_MAX_FILE_BYTES):
        self.loader = loader or FileSystemLoader()
        self.max_file_bytes = max_file_bytes
        self._scans: dict[str, tuple[object, FileScan]] = {}
        self.resolutions: dict = {}
        self.reads = 0  # files actually read and scanned (for tests and benchmarks)

    def get(self, path: str, site: Site | None = None) -> FileScan:
        key = self.loader.stat_key(path)
        if key is None:
            raise SourceReadError(f"{path}: no such file")
        if key == "dir":
            raise SourceReadError(f"{path}: is a directory, not a source file")
        hit = self._scans.get(path)
        if hit is not None and hit[0] == key:
            return hit[1]
        if self.loader.size(key) > self.max_file_bytes:
            raise LimitExceededError(
                f"{path} is {self.loader.size(key)} bytes, over the file size limit of "
                f"{self.max_file_bytes} bytes", site)
        data = self.loader.read(path)
        self.reads += 1
        text = decode_source(data, path)
        scan = scan_text(text, path, hashlib.sha1(data).hexdigest())
        self._scans[path] = (key, scan)
        return scan

    def set_loader(self, loader) -> None:
        """Read through another loader (a new snapshot); scans stay valid where keys match."""
        self.loader = loader
        self.resolutions.clear()

    def invalidate(self, path: str | None = None) -> FileScan | None:
        """Forget one file (or everything); resolutions are always dropped.  Returns the old scan."""
        self.resolutions.clear()
        if path is None:
            self._scans.clear()
            return None
        old = self._scans.pop(path, None)
        return old[1] if old else None


_IDENTIFIER = re.compile(r"[A-Za-z_]\w*")


def directive_structure(scan: FileScan) -> tuple:
    """What the walk of a file decides on: its directives (and comment states around them)."""
    return tuple((it.name, it.rest, it.starts_in_comment, it.ends_in_comment) if isinstance(it, Directive)
                 else (it.starts_in_comment, it.ends_in_comment) for it in scan.items)


def identifiers(scan: FileScan) -> frozenset[str]:
    return frozenset(_IDENTIFIER.findall("\n".join(scan.lines)))
