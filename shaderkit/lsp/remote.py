"""``lsp --server URL``: the reports browsers and phones posted to a running ``serve``
(``GET URL/diagnostics``, paged), as findings at their mapped file:line, marked with the client.

Paths in the reports are relative to the served root; ``root`` here is that folder.
"""

from __future__ import annotations

import json
import os
import urllib.parse
import urllib.request

from .findings import Finding

MAX_PAGES = 16


def fetch_clients(url: str, timeout: float = 5.0) -> list[dict]:
    """Every client of ``GET URL/diagnostics`` (following ``next``), newest first."""
    clients, offset = [], 0
    for _ in range(MAX_PAGES):
        query = urllib.parse.urlencode({"offset": offset})
        with urllib.request.urlopen(f"{url.rstrip('/')}/diagnostics?{query}", timeout=timeout) as resp:
            page = json.loads(resp.read().decode("utf-8"))
        clients += page.get("clients", [])
        offset = page.get("next")
        if offset is None:
            break
    return clients


def findings_from(clients: list[dict], root: str) -> list[Finding]:
    """One finding per located diagnostic of each client's newest report per (program, variant,
    target); the message names the client, its renderer and the revision."""
    out = []
    for client in clients:
        name = client.get("client", "?")
        newest: dict[tuple, dict] = {}
        for report in client.get("reports", ()):
            key = (report.get("program"), report.get("variant"), report.get("target"))
            if key not in newest or report.get("received", 0) > newest[key].get("received", 0):
                newest[key] = report
        for report in newest.values():
            who = name + (f" ({report['renderer']})" if report.get("renderer") else "")
            context = (f"reported by {who}: program {report.get('program')}, variant {report.get('variant')}, "
                       f"target {report.get('target')}, revision {report.get('revision')}")
            for d in report.get("diagnostics", ()):
                path = d.get("path")
                if not path or path.startswith("<"):
                    continue
                full = os.path.realpath(path if os.path.isabs(path) else os.path.join(root, path))
                related = tuple((os.path.realpath(os.path.join(root, i["path"])), i["line"], "included from here")
                                for i in d.get("included_from", ()) if i.get("path") and i.get("line"))
                out.append(Finding(full, d.get("line") or 1, d.get("column"), d.get("severity", "error"),
                                   f"[{name}] {d.get('message', '')}", [context], related, d.get("source_text")))
    return out
