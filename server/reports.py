"""Compile logs posted by clients: validated, mapped back to the sources of their revision.

The server compiles nothing; a client (browser, phone, another GPU) compiles the blobs of
revision N and posts the raw driver log.  The log is mapped with the very units that revision
served, so the line numbers are those of the text the client compiled.  The newest report
per client and program variant is kept, for a bounded number of clients.
"""

from __future__ import annotations

import re
import time
from collections import OrderedDict
from dataclasses import replace

from shaderkit.diagnostics import parse_log, remap

from .build import diagnostic_dict, rel_path
from .revisions import Revision, RevisionStore

_CLIENT = re.compile(r"[\w.:@+\- ]{1,64}")
_SECTION = re.compile(r"^(\w+)_shader\n=+\n", re.M)       # moderngl: "fragment_shader\n=====\n"
MAX_DIAGNOSTICS = 200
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
    if not isinstance(body, dict):
        raise BadReport(400, "expected a JSON object")
    unknown = set(body) - _FIELDS
    if unknown:
        raise BadReport(400, f"unknown field(s) {sorted(unknown)}")
    client = _text(body, "client", 64) or fallback_client
    if not _CLIENT.fullmatch(client):
        raise BadReport(400, "'client' may hold letters, digits and . : @ + - _ space, 1-64 of them")
    number = body.get("revision")
    if isinstance(number, bool) or not isinstance(number, int):
        raise BadReport(400, "'revision' must be an integer (the revision the client compiled)")
    rev = store.get(number)
    if rev is None:
        raise BadReport(410 if 0 < number < store.current.number else 404,
                        f"revision {number} is not served (current {store.current.number}, "
                        f"oldest kept {min(store.history, default=0)})")
    program = _text(body, "program", 200, required=True)
    entry = rev.programs.get(program)
    if entry is None:
        raise BadReport(400, f"revision {number} has no program {program!r} "
                             f"(programs: {', '.join(sorted(rev.programs)) or 'none'})")
    variant = _variant(body, entry, program)
    targets = entry["variants"][variant]
    target = _text(body, "target", 32)
    if target is None and len(targets) == 1:
        target = next(iter(targets))
    if target not in targets:
        raise BadReport(400, f"'target' must be one of {sorted(targets)}")
    stages = targets[target]["stages"]
    logs = _logs(body, stages)
    fmt = _text(body, "format", 32)
    diags = []
    for stage, text in logs.items():
        entries = [replace(d, stage=stage) for d in parse_log(text, vendor=fmt)]
        unit = rev.blobs.get(stages[stage]) if stage else None
        diags += remap(entries, unit) if unit is not None else entries
    mapped = [_as_dict(d, rev) for d in diags[:MAX_DIAGNOSTICS]]
    return {"client": client, "revision": number, "program": program, "variant": variant,
            "target": target, "vendor": _text(body, "vendor", 200), "renderer": _text(body, "renderer", 200),
            "received": time.time(), "ok": not any(d["severity"] == "error" for d in mapped),
            "errors": sum(d["severity"] == "error" for d in mapped),
            "warnings": sum(d["severity"] == "warning" for d in mapped),
            "truncated": len(diags) > MAX_DIAGNOSTICS, "diagnostics": mapped}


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
    if variant not in entry["variants"]:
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
        severity=d.severity, message=d.message, path=path, line=d.line, column=d.column,
        included_from=[(rel_path(p, root), n) for p, n in d.included_from],
        source_text=d.source_text, stage=d.stage, injected=d.injected,
        output_line=d.output_line, output_column=d.output_column, code=d.code,
        vendor=d.vendor, raw=d.raw)


class DiagnosticsBoard:
    """Newest report per (client, program, variant, target); least recently heard clients go."""

    def __init__(self, max_clients: int, max_reports: int):
        self.max_clients = max_clients
        self.max_reports = max_reports
        self.clients: OrderedDict[str, dict] = OrderedDict()
        self.version = 0

    def record(self, report: dict) -> None:
        self.version += 1
        client = self.clients.pop(report["client"], None) or {
            "client": report["client"], "reports": OrderedDict()}
        client.update(vendor=report["vendor"], renderer=report["renderer"], last_seen=report["received"])
        reports = client["reports"]
        key = (report["program"], report["variant"], report["target"])
        reports.pop(key, None)
        reports[key] = report
        while len(reports) > self.max_reports:
            reports.popitem(last=False)
        self.clients[report["client"]] = client
        while len(self.clients) > self.max_clients:
            self.clients.popitem(last=False)

    def as_json(self) -> dict:
        return {"clients": [
            {"client": c["client"], "vendor": c["vendor"], "renderer": c["renderer"],
             "last_seen": c["last_seen"], "errors": sum(r["errors"] for r in c["reports"].values()),
             "reports": list(reversed(c["reports"].values()))}
            for c in reversed(self.clients.values())]}
