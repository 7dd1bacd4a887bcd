"""What an analysis reports: findings (plain data, no LSP types: ``server.py`` turns them into
LSP diagnostics) per owner, and a compiler diagnostic mapped to one."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Finding:
    """One diagnostic at an original file's line, seen in one or more contexts (program/variant/target)."""
    path: str
    line: int                  # 1-based
    column: int | None         # 1-based
    severity: str              # error / warning / note / info
    message: str
    contexts: list[str] = field(default_factory=list)
    related: tuple = ()        # ((path, line, message), ...)
    source_line: str | None = None

    def group_key(self) -> tuple:
        return (self.path, self.line, self.column, self.severity, self.message)


@dataclass
class Analysis:
    """What one edit produced: findings per owner ("program NAME", "file PATH", "manifest")."""
    owners: dict[str, list[Finding]] = field(default_factory=dict)
    reset: bool = False                     # the manifest changed: owners not listed are gone
    logs: list[str] = field(default_factory=list)
    unavailable: list[str] = field(default_factory=list)   # compiler-missing messages
    compiled: int = 0
    capped: bool = False


def finding_from_diagnostic(d, units: dict, context: str, manifest_path: str) -> Finding:
    """A compiler diagnostic as a finding; one with no usable place (no path, no line, a
    ``<...>`` name) goes to line 1 of its stage file, or of the manifest."""
    path, line = d.path, d.line
    if path is None or line is None or line < 1 or path.startswith("<"):
        stage = d.stage if d.stage in units else next(iter(units), None)
        path = units[stage].path if stage else manifest_path
        line = 1
    related = tuple((p, n, "included from here") for p, n in d.included_from)
    if d.injected:
        related += ((manifest_path, 1, f"injected: {d.injected}"),)
    return Finding(path, line, d.column, d.severity, d.message, [context], related, d.source_text)
