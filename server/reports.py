"""Compile logs posted by clients: validated, mapped back to the sources of their revision.

The server compiles nothing; a client (browser, phone, another GPU) compiles the blobs of
revision N and posts the raw driver log.  The log is mapped with the very units that revision
served, so the line numbers are those of the text the client compiled.  The newest report
per client and program variant is kept, for a bounded number of clients and bytes: each
report is stored as its JSON bytes (encoded once) plus a short preview for the status page,
and the oldest reports go first when a client or the board is over its byte budget.
"""

from __future__ import annotations

import json
import re
import time
from collections import OrderedDict
from dataclasses import dataclass, replace

from shaderkit.bundle import program_targets, variant_entry
from shaderkit.diagnostics import parse_log, remap

from .build import diagnostic_dict, rel_path, render_diagnostic
from .revisions import Revision, RevisionStore

_CLIENT = re.compile(r"[\w.:@+\- ]{1,64}")
_SECTION = re.compile(r"^(\w+)_shader\n=+\n", re.M)       # moderngl: "fragment_shader\n=====\n"
MAX_DIAGNOSTICS = 200
MAX_TEXT = 1000            # characters kept of a diagnostic's message, raw line, source line
PREVIEW = 3                # diagnostics per report rendered on the status page
_FIELDS = {"client", "revision", "program", "variant", "defines", "target", "stage", "log", "logs",
           "vendor", "renderer", "format"}


class BadReport(Exception):
    def __init__(self, status: int, reason: str):
        super().__init__(reason)
        self.status = status
        self.reason = reason


def _text(body: dict, key: str, limit: int, required: bool = False) -> str | None:
    value = body.get(key)
    if value is None:
        if required:
            raise BadReport(400, f"'{key}' is required")
        return None
    if not isinstance(value, str):
        raise BadReport(400, f"'{key}' must be a string")
    if len(value) > limit:
        raise BadReport(400, f"'{key}' is longer than {limit} characters")
    return value


def map_report(body, store: RevisionStore, fallback_client: str) -> dict:
    """One validated, mapped report (raises ``BadReport``)."""
    return map_for_revision(body, report_revision(body, store), fallback_client)


def report_revision(body, store: RevisionStore) -> Revision:
    """The revision a report is about (event loop: reads the store); raises ``BadReport``."""
    if not isinstance(body, dict):
        raise BadReport(400, "expected a JSON object")
    number = body.get("revision")
    if isinstance(number, bool) or not isinstance(number, int):
        raise BadReport(400, "'revision' must be an integer (the revision the client compiled)")
    rev = store.get(number)
    if rev is None:
        raise BadReport(410 if 0 < number < store.current.number else 404,
                        f"revision {number} is not served (current {store.current.number}, "
                        f"oldest kept {min(store.history, default=0)})")
    return rev


def map_for_revision(body, rev: Revision, fallback_client: str) -> dict:
    """Validate and map a report against ``rev`` (touches nothing shared: any thread)."""
    if not isinstance(body, dict):
        raise BadReport(400, "expected a JSON object")
    unknown = set(body) - _FIELDS
    if unknown:
        raise BadReport(400, f"unknown field(s) {sorted(unknown)}")
    client = _text(body, "client", 64) or fallback_client
    if not _CLIENT.fullmatch(client):
        raise BadReport(400, "'client' may hold letters, digits and . : @ + - _ space, 1-64 of them")
    number = rev.number
    program = _text(body, "program", 200, required=True)
    entry = rev.programs.get(program)
    if entry is None:
        raise BadReport(400, f"revision {number} has no program {program!r} "
                             f"(programs: {', '.join(sorted(rev.programs)) or 'none'})")
    variant = _variant(body, entry, program)
    targets = program_targets(entry)
    target = _text(body, "target", 32)
    if target is None and len(targets) == 1:
        target = next(iter(targets))
    if target not in targets:
        raise BadReport(400, f"'target' must be one of {sorted(targets)}")
    found = variant_entry(entry, variant, target)
    if found is None:
        raise BadReport(400, f"program {program} has no variant {variant!r} at {target} at this revision")
    stages = found["stages"]   # a matrix revision's are residuals: their origin maps hold for every variant
    logs = _logs(body, stages)
    fmt = _text(body, "format", 32)
    diags, total = [], 0
    for stage, text in logs.items():
        parsed = parse_log(text, vendor=fmt)
        total += len(parsed)
        # only what is kept is mapped: a huge log costs its parse, not 1000s of remaps
        entries = [replace(d, stage=stage) for d in parsed[:max(0, MAX_DIAGNOSTICS - len(diags))]]
        unit = rev.blobs.get(stages[stage]) if stage else None
        diags += remap(entries, unit) if unit is not None else entries
    mapped = [_as_dict(d, rev) for d in diags[:MAX_DIAGNOSTICS]]
    return {"client": client, "revision": number, "program": program, "variant": variant,
            "target": target, "vendor": _text(body, "vendor", 200), "renderer": _text(body, "renderer", 200),
            "received": time.time(), "ok": not any(d["severity"] == "error" for d in mapped),
            "errors": sum(d["severity"] == "error" for d in mapped),
            "warnings": sum(d["severity"] == "warning" for d in mapped),
            "truncated": total > len(mapped), "diagnostics": mapped}


def _variant(body: dict, entry: dict, program: str) -> str:
    variant = _text(body, "variant", 2000)
    defines = body.get("defines")
    if variant is not None and defines is not None:
        raise BadReport(400, "give 'variant' or 'defines', not both")
    if variant is None:
        if defines is not None and not isinstance(defines, dict):
            raise BadReport(400, "'defines' must be an object {NAME: integer}")
        values = {name: axis["default"] for name, axis in entry["axes"].items()}
        for name, value in (defines or {}).items():
            if name not in values:
                raise BadReport(400, f"program {program} has no axis {name!r}")
            if isinstance(value, bool) or not isinstance(value, int):
                raise BadReport(400, f"'defines.{name}' must be an integer")
            values[name] = value
        variant = ",".join(f"{k}={v}" for k, v in sorted(values.items()))
    if not any(variant_entry(entry, variant, t) for t in program_targets(entry)):
        raise BadReport(400, f"program {program} has no variant {variant!r} at this revision")
    return variant


def _logs(body: dict, stages: dict) -> dict:
    """{stage or None: log text}: ``logs`` per stage, or one ``log`` (moderngl-style split)."""
    if ("log" in body) == ("logs" in body):
        raise BadReport(400, "give exactly one of 'log' (text) or 'logs' ({stage: text})")
    if "logs" in body:
        logs = body["logs"]
        if not isinstance(logs, dict) or not all(isinstance(v, str) for v in logs.values()):
            raise BadReport(400, "'logs' must be an object {stage: log text}")
    else:
        log = _text(body, "log", 1 << 20)
        stage = _text(body, "stage", 32)
        parts = _SECTION.split(log)
        if stage is not None:
            logs = {stage: log}
        elif len(parts) >= 3:
            logs = {parts[k]: parts[k + 1] for k in range(1, len(parts) - 1, 2)}
        elif len(stages) == 1:
            logs = {next(iter(stages)): log}
        else:
            return {None: log}        # a link log, or no stage given: program-level entries
    for stage in logs:
        if stage not in stages:
            raise BadReport(400, f"no stage {stage!r} in this program (stages: {', '.join(sorted(stages))})")
    return logs


def _as_dict(d, rev: Revision) -> dict:
    root = rev.snapshot.root
    path = rel_path(d.path, root)
    return diagnostic_dict(
        severity=d.severity, message=_cut(d.message), path=path, line=d.line, column=d.column,
        included_from=[(rel_path(p, root), n) for p, n in d.included_from[:16]],
        source_text=_cut(d.source_text), stage=d.stage, injected=d.injected,
        output_line=d.output_line, output_column=d.output_column, code=d.code,
        vendor=d.vendor, raw=_cut(d.raw))


def _cut(text):
    if isinstance(text, str) and len(text) > MAX_TEXT:
        return text[:MAX_TEXT] + f"... [{len(text) - MAX_TEXT} more characters]"
    return text


def encode(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


@dataclass
class StoredReport:
    """One kept report: its JSON (what GET /diagnostics sends) and a status-page preview."""
    program: str
    variant: str
    target: str
    revision: int
    ok: bool
    errors: int
    warnings: int
    json: bytes
    preview: tuple[dict, ...]     # the first PREVIEW diagnostics: {severity, rendered}
    more: int                     # diagnostics not in the preview
    size: int                     # bytes counted against the budgets


def stored_report(report: dict, max_bytes: int) -> StoredReport:
    """Encode once (any thread); a report over ``max_bytes`` keeps fewer diagnostics."""
    body = encode(report)
    while len(body) > max_bytes and report["diagnostics"]:
        report = dict(report, truncated=True,
                      diagnostics=report["diagnostics"][:len(report["diagnostics"]) // 2])
        body = encode(report)
    diags = report["diagnostics"]
    preview = tuple({"severity": d["severity"], "rendered": _cut(render_diagnostic(d))}
                    for d in diags[:PREVIEW])
    size = len(body) + sum(len(p["rendered"]) for p in preview) + 512
    return StoredReport(report["program"], report["variant"], report["target"], report["revision"],
                        report["ok"], report["errors"], report["warnings"], body, preview,
                        len(diags) - len(preview), size)


class DiagnosticsBoard:
    """Newest report per (client, program, variant, target), bounded three ways: clients
    (least recently heard go), reports per client, and bytes per client and in all (the
    oldest reports go first)."""

    def __init__(self, max_clients: int, max_reports: int, max_client_bytes: int = 1 << 20,
                 max_total_bytes: int = 16 << 20):
        self.max_clients = max_clients
        self.max_reports = max_reports
        self.max_client_bytes = max_client_bytes
        self.max_total_bytes = max_total_bytes
        self.clients: OrderedDict[str, dict] = OrderedDict()
        self.bytes = 0
        self.version = 0
        self.dropped = 0            # reports dropped to stay within the bounds

    def record(self, report: dict, stored: StoredReport | None = None) -> StoredReport:
        stored = stored or stored_report(report, self.max_client_bytes)
        self.version += 1
        client = self.clients.pop(report["client"], None) or {
            "client": report["client"], "reports": OrderedDict(), "bytes": 0}
        client.update(vendor=report["vendor"], renderer=report["renderer"], last_seen=report["received"])
        reports = client["reports"]
        key = (stored.program, stored.variant, stored.target)
        self._drop(client, key)
        reports[key] = stored
        client["bytes"] += stored.size
        self.bytes += stored.size
        while len(reports) > self.max_reports or (client["bytes"] > self.max_client_bytes
                                                  and len(reports) > 1):
            self._drop(client, next(iter(reports)))
        self.clients[report["client"]] = client
        while len(self.clients) > self.max_clients:
            self._forget(next(iter(self.clients)))
        while self.bytes > self.max_total_bytes and self.clients:
            oldest = next(iter(self.clients))
            if oldest == report["client"] and len(self.clients) > 1:
                oldest = list(self.clients)[1]
            victim = self.clients[oldest]
            if len(victim["reports"]) > 1:
                self._drop(victim, next(iter(victim["reports"])))
            else:
                self._forget(oldest)
        return stored

    def _drop(self, client: dict, key) -> None:
        old = client["reports"].pop(key, None)
        if old is not None:
            client["bytes"] -= old.size
            self.bytes -= old.size
            self.dropped += 1

    def _forget(self, name: str) -> None:
        client = self.clients.pop(name)
        self.bytes -= client["bytes"]
        self.dropped += len(client["reports"])

    @staticmethod
    def _head(c: dict) -> dict:
        return {"client": c["client"], "vendor": c["vendor"], "renderer": c["renderer"],
                "last_seen": c["last_seen"], "errors": sum(r.errors for r in c["reports"].values()),
                "reports_kept": len(c["reports"]), "bytes": c["bytes"]}

    def page(self, offset: int = 0, max_bytes: int = 1 << 20, client: str | None = None,
             head: dict | None = None) -> bytes:
        """GET /diagnostics: clients newest first from ``offset``, whole clients up to
        ``max_bytes`` (at least one); ``next`` is the offset of the following page or null."""
        names = [n for n in reversed(self.clients) if client is None or n == client]
        parts, size, k = [], 0, offset
        while k < len(names):
            c = self.clients[names[k]]
            reports = list(reversed(c["reports"].values()))
            if parts and size + c["bytes"] > max_bytes:
                break
            entry = encode(self._head(c))[:-1] + b',"reports":[' + \
                b",".join(r.json for r in reports) + b"]}"
            parts.append(entry)
            size += len(entry)
            k += 1
        doc = dict(head or {}, clients_total=len(names), offset=offset,
                   next=k if k < len(names) else None, bytes_kept=self.bytes,
                   limits={"clients": self.max_clients, "reports_per_client": self.max_reports,
                           "client_bytes": self.max_client_bytes, "total_bytes": self.max_total_bytes,
                           "page_bytes": max_bytes})
        return encode(doc)[:-1] + b',"clients":[' + b",".join(parts) + b"]}\n"

    def summary(self, clients: int = 16, reports: int = 8) -> list[dict]:
        """The status page's view: the newest clients and reports, previews only (bounded)."""
        out = []
        for name in list(reversed(self.clients))[:clients]:
            c = self.clients[name]
            kept = list(reversed(c["reports"].values()))
            out.append(dict(self._head(c), reports=kept[:reports], more_reports=max(0, len(kept) - reports)))
        return out

    def as_json(self) -> dict:
        """Everything kept, decoded (tests, tools; the server pages with ``page``)."""
        return {"clients": [
            dict(self._head(c), reports=[json.loads(r.json) for r in reversed(c["reports"].values())])
            for c in reversed(self.clients.values())]}
