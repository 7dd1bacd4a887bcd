"""Expansion memo: replay an include's whole walk when nothing it depended on has changed.

Walking an included file is a function of: the files it reads (their scans, and the include
look-ups that found them), the macros it looks up, the include-once state it asks about, and
the limits.  A recording keeps those inputs as they were at entry, and the walk's effects as
they were produced (output chunks, origin runs, macro and once-state changes).  A later walk
of any unit that meets the same inputs replays the effects instead of walking again; nested
includes replay inside a recording, so their inputs become the outer recording's inputs.

Inputs are taken conservatively (every name looked up, compared by value), so a replay can be
missed but never wrong; the differential tests run with the memo on.
"""

from __future__ import annotations

from dataclasses import dataclass

from .origin import IncludeInstance, Run

MAX_ENTRIES_PER_FILE = 8


@dataclass(frozen=True)
class Entry:
    inputs: tuple            # (name, value at entry) for every macro looked up
    once_inputs: tuple       # (path, in once, in maybe_once) for every include-once question
    scans: tuple             # (path, scan) of every file consulted
    probes: tuple            # include candidates that must still be missing
    depth: int               # deepest nesting below the included file (itself = 1)
    chunks: tuple
    runs: tuple              # Run with out_start and instance relative to the entry
    instances: tuple         # (path, parent relative or None for the includer, site_line)
    defs_changed: tuple      # (name, value or None for undefined)
    once_added: frozenset
    maybe_once_added: frozenset
    tested_added: frozenset
    files_added: tuple
    line_directives: tuple   # (relative out_line, number, source)
    nbytes: int
    ends_in_comment: bool


class Recording:
    __slots__ = ("names", "once_log", "scan_log", "probe_log", "chunks", "runs", "instances",
                 "line_count", "out_bytes", "defs", "once", "maybe_once", "tested", "files",
                 "line_directives")

    def __init__(self, walk):
        self.names = len(walk.log_names)
        self.once_log = len(walk.log_once)
        self.scan_log = len(walk.log_scans)
        self.probe_log = len(walk.log_probes)
        self.chunks = len(walk.chunks)
        self.runs = len(walk.omap.runs)
        self.instances = len(walk.omap.instances)
        self.line_count = walk.omap.line_count
        self.out_bytes = walk.out_bytes
        self.defs = dict(walk.table.defs)
        self.once = set(walk.once)
        self.maybe_once = set(walk.maybe_once)
        self.tested = len(walk.table.tested)
        self.files = len(walk.files)
        self.line_directives = len(walk.line_directives)

    def finish(self, walk, path: str, scan) -> Entry:
        """The entry for the walk of ``path`` (whose own scan is an input too)."""
        table = walk.table
        names = dict.fromkeys(walk.log_names[self.names:])
        inputs = tuple((n, table.lookup_in(self.defs, n)) for n in names)
        once_paths = dict.fromkeys(walk.log_once[self.once_log:])
        once_inputs = tuple((p, p in self.once, p in self.maybe_once) for p in once_paths)
        base = self.instances
        instances, depth = [], {}
        for k, inst in enumerate(walk.omap.instances[base:]):
            rel_parent = None if inst.parent < base else inst.parent - base
            depth[k] = 1 if rel_parent is None else depth[rel_parent] + 1
            instances.append((inst.path, rel_parent, inst.site_line))
        runs = tuple(Run(r.out_start - self.line_count, r.count, r.instance - base if r.instance >= 0 else -1,
                         r.src_start, r.column_offset, r.injected) for r in walk.omap.runs[self.runs:])
        cur = table.defs
        changed = tuple((k, cur.get(k)) for k in cur.keys() | self.defs.keys()
                        if cur.get(k) is not self.defs.get(k))
        files = list(walk.files.items())[self.files:]
        return Entry(
            inputs=inputs, once_inputs=once_inputs,
            scans=tuple(dict([(path, scan)] + walk.log_scans[self.scan_log:]).items()),
            probes=tuple(dict.fromkeys(walk.log_probes[self.probe_log:])),
            depth=max(depth.values(), default=1), chunks=tuple(walk.chunks[self.chunks:]), runs=runs,
            instances=tuple(instances), defs_changed=changed,
            once_added=frozenset(walk.once - self.once),
            maybe_once_added=frozenset(walk.maybe_once - self.maybe_once),
            tested_added=frozenset(table.tested[self.tested:]), files_added=tuple(files),
            line_directives=tuple((d.out_line - self.line_count, d.number, d.source)
                                  for d in walk.line_directives[self.line_directives:]),
            nbytes=walk.out_bytes - self.out_bytes, ends_in_comment=walk.out_in_comment)


def usable(walk, entry: Entry) -> bool:
    """Would walking the file now do exactly what the recording saw?"""
    lookup = walk.table.lookup_in
    defs = walk.table.defs
    if any(lookup(defs, name) != value for name, value in entry.inputs):
        return False
    once, maybe = walk.once, walk.maybe_once
    if any((p in once) != a or (p in maybe) != b for p, a, b in entry.once_inputs):
        return False
    if any(p in walk.on_stack for p, _ in entry.scans):
        return False  # a cycle now: walk it, so the error is raised with its chain
    limits = walk.pp.limits
    if (len(walk.stack) + entry.depth > limits.max_include_depth
            or walk.out_bytes + entry.nbytes > limits.max_output_bytes
            or len(walk.omap.instances) + len(entry.instances) > limits.max_includes + 1):
        return False
    cache, stat = walk.cache, walk.loader.stat_key
    try:
        if any(cache.get(p) is not scan for p, scan in entry.scans):
            return False
    except Exception:  # vanished or unreadable: the real walk reports it properly
        return False
    return all(stat(p) is None for p in entry.probes)


def replay(walk, entry: Entry, includer: int, site_line: int) -> None:
    walk.log_names.extend(n for n, _ in entry.inputs)
    walk.log_once.extend(p for p, _, _ in entry.once_inputs)
    walk.log_scans.extend(entry.scans)
    walk.log_probes.extend(entry.probes)
    omap = walk.omap
    base = len(omap.instances)
    for k, (path, parent, site) in enumerate(entry.instances):
        omap.instances.append(IncludeInstance(path, includer if parent is None else base + parent,
                                              site_line if k == 0 else site))
    line0 = omap.line_count
    for r in entry.runs:
        omap._append(Run(line0 + r.out_start, r.count, base + r.instance if r.instance >= 0 else -1,
                         r.src_start, r.column_offset, r.injected))
    walk.chunks.extend(entry.chunks)
    defs = walk.table.defs
    for name, value in entry.defs_changed:
        if value is None:
            defs.pop(name, None)
        else:
            defs[name] = value
    walk.once |= entry.once_added
    walk.maybe_once |= entry.maybe_once_added
    walk.table.tested.extend(entry.tested_added)
    scans = dict(entry.scans)
    for path, digest in entry.files_added:
        walk.files.setdefault(path, digest)
        walk.sources.setdefault(path, scans[path].lines)
    walk.probes.extend(entry.probes)
    from .unit import LineDirective
    walk.line_directives.extend(LineDirective(line0 + o, n, s) for o, n, s in entry.line_directives)
    walk.out_bytes += entry.nbytes
    walk.out_in_comment = entry.ends_in_comment


def remember(store: dict, key, entry: Entry) -> None:
    entries = store.setdefault(key, [])
    entries.append(entry)
    if len(entries) > MAX_ENTRIES_PER_FILE:
        del entries[0]
