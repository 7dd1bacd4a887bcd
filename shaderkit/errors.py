"""One error hierarchy for the whole toolchain.

Every error keeps its structured fields as attributes and renders human text in ``__str__``;
classes mix in the matching builtin so callers may catch either.  The CLI maps
``ShaderSourceError`` to exit code 1 (the shader is wrong) and ``ShaderkitError`` to 2
(usage, I/O, limits), and never prints a traceback for either.
"""

from __future__ import annotations

from typing import NamedTuple


class Site(NamedTuple):
    """A position in an original source file (1-based line; column 1-based or None)."""

    path: str
    line: int
    column: int | None = None

    def __str__(self) -> str:
        from .paths import display_path

        col = f":{self.column}" if self.column else ""
        return f"{display_path(self.path)}:{self.line}{col}"


class ShaderkitError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code = 2


class UsageError(ShaderkitError, ValueError):
    """Bad arguments from the caller (CLI or API)."""


class ShaderSourceError(ShaderkitError):
    """Something is wrong in a shader source; carries where, and the include chain."""

    exit_code = 1

    def __init__(self, message: str, site: Site | None = None,
                 included_from: tuple[Site, ...] = ()):
        super().__init__(message)
        self.message = message
        self.site = site
        self.included_from = included_from

    def __str__(self) -> str:
        head = f"{self.site}: error: {self.message}" if self.site else f"error: {self.message}"
        tail = "".join(f"\n    included from {s}" for s in self.included_from)
        return head + tail


class ManifestError(ShaderSourceError, ValueError):
    """The program manifest is malformed or names something that does not exist."""

    exit_code = 2


class PreprocessError(ShaderSourceError):
    """Malformed directive, bad conditional structure, bad expression."""


class IncludeNotFoundError(PreprocessError, FileNotFoundError):
    def __init__(self, message: str, site: Site | None, included_from=(), searched=()):
        super().__init__(message, site, included_from)
        self.searched = tuple(searched)


class IncludeEscapeError(PreprocessError, PermissionError):
    """A resolved include lies outside every include root (through ``..`` or a symlink)."""


class IncludeCycleError(PreprocessError, RecursionError):
    def __init__(self, message: str, site: Site | None, chain: tuple[Site, ...]):
        super().__init__(message, site)
        self.chain = chain


class LimitExceededError(PreprocessError):
    """Include depth, output size or file size over the configured limit."""

    exit_code = 2


class SourceDecodeError(PreprocessError, UnicodeError):
    """A source file is not UTF-8; names the file and line of the first bad byte."""


class SourceReadError(ShaderkitError, OSError):
    """A file could not be read at all (missing top-level file, directory, permissions)."""


class CompilerUnavailableError(ShaderkitError, RuntimeError):
    """A real compiler backend (GL context, glslangValidator) is missing on this machine."""
