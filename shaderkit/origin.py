"""The origin map: every line of a flattened source -> where it came from.

Stored as runs (consecutive output lines that come from consecutive lines of one included
file instance), so building it costs one entry per code span, not per line, and a lookup is
a bisection.  Lines the tool wrote itself (``#version``, injected defines, comment fix-ups)
are runs with ``injected`` set and no source file.
"""

from __future__ import annotations

import bisect
import json
from typing import Iterable, NamedTuple


class IncludeInstance(NamedTuple):
    """One inclusion of a file: the file, and the ``#include`` site that pulled it in."""

    path: str
    parent: int | None  # index of the including instance, None for the top-level file
    site_line: int      # line of the #include in the parent (0 for the top-level file)


class Origin(NamedTuple):
    """Where one output line comes from."""

    path: str | None          # None for a line the tool injected
    line: int                 # 1-based line in ``path`` (0 when injected)
    column_offset: int        # source column = output column + column_offset
    injected: str | None      # what the tool injected ("version", "define NAME", ...)
    included_from: tuple[tuple[str, int], ...]  # (path, line) of #include sites, innermost first


class Run(NamedTuple):
    out_start: int      # first output line of the run (1-based)
    count: int
    instance: int       # index into OriginMap.instances; -1 for injected lines
    src_start: int      # source line of the first output line
    column_offset: int = 0
    injected: str | None = None


class OriginMap:
    def __init__(self, instances: Iterable[IncludeInstance] = (), runs: Iterable[Run] = ()):
        self.instances: list[IncludeInstance] = list(instances)
        self.runs: list[Run] = []
        self._starts: list[int] = []
        self.line_count = 0
        for run in runs:
            self._append(run)

    # -- building ---------------------------------------------------------------------
    def add_instance(self, path: str, parent: int | None, site_line: int) -> int:
        self.instances.append(IncludeInstance(path, parent, site_line))
        return len(self.instances) - 1

    def add_source(self, instance: int, src_start: int, count: int, column_offset: int = 0) -> None:
        if count <= 0:
            return
        last = self.runs[-1] if self.runs else None
        if (last is not None and last.instance == instance and last.injected is None
                and last.column_offset == column_offset == 0
                and last.src_start + last.count == src_start):
            self.runs[-1] = Run(last.out_start, last.count + count, instance, last.src_start)
            self.line_count += count
            return
        self._append(Run(self.line_count + 1, count, instance, src_start, column_offset))

    def add_injected(self, what: str, count: int = 1, instance: int = -1, src_line: int = 0) -> None:
        """Lines written by the tool; ``instance``/``src_line`` name the line it stands for, if any."""
        self._append(Run(self.line_count + 1, count, instance, src_line, 0, what))

    def _append(self, run: Run) -> None:
        self.runs.append(run)
        self._starts.append(run.out_start)
        self.line_count = run.out_start + run.count - 1

    # -- lookup -----------------------------------------------------------------------
    def origin(self, out_line: int) -> Origin | None:
        """Origin of a 1-based output line, or None when the line does not exist."""
        if out_line < 1 or out_line > self.line_count:
            return None
        run = self.runs[bisect.bisect_right(self._starts, out_line) - 1]
        if run.instance < 0:
            return Origin(None, 0, 0, run.injected, ())
        inst = self.instances[run.instance]
        line = run.src_start + (out_line - run.out_start if run.injected is None else 0)
        return Origin(inst.path, line, run.column_offset, run.injected, self.include_chain(run.instance))

    def include_chain(self, instance: int) -> tuple[tuple[str, int], ...]:
        chain = []
        inst = self.instances[instance]
        while inst.parent is not None:
            parent = self.instances[inst.parent]
            chain.append((parent.path, inst.site_line))
            inst = parent
        return tuple(chain)

    # -- serialisation ----------------------------------------------------------------
    def to_json_obj(self) -> dict:
        paths = sorted({i.path for i in self.instances})
        index = {p: k for k, p in enumerate(paths)}
        return {
            "version": 1,
            "lines": self.line_count,
            "files": paths,
            "instances": [[index[i.path], i.parent, i.site_line] for i in self.instances],
            "runs": [[r.out_start, r.count, r.instance, r.src_start, r.column_offset, r.injected]
                     for r in self.runs],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_json_obj(), separators=(",", ":"))

    @classmethod
    def from_json_obj(cls, obj: dict) -> "OriginMap":
        files = obj["files"]
        instances = [IncludeInstance(files[f], parent, site) for f, parent, site in obj["instances"]]
        runs = [Run(*r) for r in obj["runs"]]
        return cls(instances, runs)

    def relocated(self, path_map) -> "OriginMap":
        """A copy whose paths are passed through ``path_map`` (e.g. to make them root-relative)."""
        return OriginMap([IncludeInstance(path_map(i.path), i.parent, i.site_line)
                          for i in self.instances], self.runs)
