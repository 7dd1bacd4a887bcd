"""``cli.py bench lsp``: keystroke-to-diagnostic latency of ``cli.py lsp`` on compose.frag's
include tree, against running glslangValidator on the edited file alone.

Per planted error (``--edits N``, files and lines drawn with a fixed seed from the ``return``
statements of the files compose.frag includes): the file is opened in the server (unsaved, the
disk is never written), one ``didChange`` turns ``return x`` into ``return planted_K + x``, and
the clock stops at the first ``publishDiagnostics`` for that file with an error naming
``planted_K`` on the planted line (10 s: a miss).  The text is then restored and the
diagnostics awaited clear.  The baseline runs ``glslangValidator -S frag`` on the edited file's
text alone (what an editor plugin without the project's includes and variants can do) and counts
an error naming ``planted_K`` on the right line as placed.

Before the edits, the cold figure: a fresh server, ``didOpen`` of compose.frag, to its first
``publishDiagnostics`` (the default variants) and to the server's ``checked compose.frag`` log
line (every reachable variant compiled or capped); each later first open of a file is waited
out to its ``checked`` line before its edit is timed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import latency_summary, stage, steps, tick

ROOT = Path(__file__).resolve().parents[1]
RETURN = re.compile(r"^(\s+)return\b")


def _sites(shaders: Path, edits: int, seed: int) -> list[tuple[str, int]]:
    from shaderkit.lsp import navigation as nav

    read = lambda p: Path(p).read_text(encoding="utf-8")
    files = nav.include_closure(str(shaders / "compose.frag"), read, [str(shaders)])
    sites = [(f, n) for f in files for n, line in enumerate(read(f).split("\n")) if RETURN.match(line)]
    random.Random(seed).shuffle(sites)
    return sites[:edits]


def _compiled_lines(shaders: Path) -> dict[str, set[int]]:
    """{file: 0-based lines} that some reachable variant's stage texts contain (a planted error
    elsewhere is in code no declared variant compiles: nothing can report it)."""
    from shaderkit.programs import load_manifest
    from shaderkit.variants import VariantResolver

    manifest = load_manifest(str(shaders / "programs.toml"))
    resolver = VariantResolver(manifest)
    seen: dict[str, set[int]] = {}
    done = set()
    for program in manifest.programs.values():
        for target in manifest.targets:
            for key in resolver.reachable_keys(program):
                for unit in resolver.resolve(key, target).units.values():
                    if id(unit) in done:
                        continue
                    done.add(id(unit))
                    om = unit.origin_map
                    for run in om.runs:
                        if run.injected is None and run.instance >= 0:
                            seen.setdefault(om.instances[run.instance].path, set()).update(
                                range(run.src_start - 1, run.src_start - 1 + run.count))
    return seen


def _plant(text: str, line: int, k: int) -> str:
    lines = text.split("\n")
    lines[line] = RETURN.sub(lambda m: f"{m.group(1)}return planted_{k} +", lines[line], count=1)
    return "\n".join(lines)


def _glslang(text: str, line: int, k: int) -> tuple[float, bool]:
    exe = shutil.which("glslangValidator")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "edited.glsl")
        Path(path).write_text(text)
        start = time.perf_counter()
        proc = subprocess.run([exe, "-S", "frag", path], capture_output=True, text=True, check=False)
        seconds = time.perf_counter() - start
    placed = any(f"planted_{k}" in l and re.search(rf":{line + 1}:", l) for l in proc.stdout.splitlines())
    return seconds, placed


async def _lsp_run(shaders: Path, sites, timeout: float) -> tuple[list[float], int, int, dict]:
    from lsprotocol import types
    from pygls.lsp.client import LanguageClient
    from pygls.uris import from_fs_path

    client = LanguageClient("lsp-bench", "1")
    published: dict[str, list] = {}
    event = asyncio.Event()

    @client.feature(types.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    def _diags(params):
        published[params.uri] = (time.perf_counter(), params.diagnostics)
        first_seen.setdefault(params.uri, published[params.uri][0])
        event.set()

    logs: list[tuple[float, str]] = []
    first_seen: dict[str, float] = {}

    @client.feature(types.WINDOW_LOG_MESSAGE)
    def _log(params):
        logs.append((time.perf_counter(), params.message))
        event.set()

    def checked(path, since):   # the server's log line that ends an analysis of every reachable variant
        text = f"checked {os.path.relpath(path, shaders)}:"
        return next((t for t, m in logs if t >= since and text in m), None)

    async def until(pred, limit):
        end = time.perf_counter() + limit
        while not pred():
            left = end - time.perf_counter()
            if left <= 0:
                return False
            event.clear()
            try:
                await asyncio.wait_for(event.wait(), min(left, 0.2))
            except TimeoutError:
                pass
        return True

    await client.start_io(sys.executable, "cli.py", "lsp", cwd=str(ROOT))
    await client.initialize_async(types.InitializeParams(capabilities=types.ClientCapabilities(),
                                                         root_uri=from_fs_path(str(shaders))))
    client.initialized(types.InitializedParams())
    latencies, placed, missed = [], 0, 0
    versions: dict[str, int] = {}
    try:
        # cold: the first open of compose.frag in a fresh server (its whole include tree unresolved)
        compose = str(shaders / "compose.frag")
        uri = from_fs_path(compose)
        versions[uri] = 1
        start = time.perf_counter()
        client.text_document_did_open(types.DidOpenTextDocumentParams(
            types.TextDocumentItem(uri, "glsl", 1, Path(compose).read_text(encoding="utf-8"))))
        await until(lambda: uri in published and checked(compose, start), 60)
        cold = {"first_diagnostics_ms": round(1000 * (first_seen[uri] - start), 1),
                "every_reachable_variant_ms": round(1000 * ((checked(compose, start) or start) - start), 1)}
        for k, (path, line) in enumerate(sites):
            uri = from_fs_path(path)
            original = Path(path).read_text(encoding="utf-8")
            if uri not in versions:
                versions[uri] = 1
                client.text_document_did_open(types.DidOpenTextDocumentParams(
                    types.TextDocumentItem(uri, "glsl", 1, original)))
                opened = time.perf_counter()   # first open: wait until every reachable variant is checked
                await until(lambda uri=uri, path=path, opened=opened: uri in published and checked(path, opened), 30)

            def hit(uri=uri, k=k, line=line):
                got = published.get(uri)
                return got is not None and any(
                    f"planted_{k}" in d.message and d.range.start.line == line for d in got[1])

            versions[uri] += 1
            start = time.perf_counter()
            client.text_document_did_change(types.DidChangeTextDocumentParams(
                types.VersionedTextDocumentIdentifier(versions[uri], uri),
                [types.TextDocumentContentChangeWholeDocument(_plant(original, line, k))]))
            if await until(hit, timeout):
                latencies.append(published[uri][0] - start)
                placed += 1
            else:
                missed += 1
            versions[uri] += 1
            client.text_document_did_change(types.DidChangeTextDocumentParams(
                types.VersionedTextDocumentIdentifier(versions[uri], uri),
                [types.TextDocumentContentChangeWholeDocument(original)]))
            await until(lambda uri=uri: not any("planted_" in d.message for d in published.get(uri, (0, []))[1]),
                        timeout)
            tick()
    finally:
        await client.shutdown_async(None)
        client.exit(None)
        await client.stop()
    return latencies, placed, missed, cold


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench lsp", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--edits", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--timeout", type=float, default=10.0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    shaders = ROOT / "shaders"
    sites = _sites(shaders, args.edits, args.seed)
    # steps: the reachable lines, each planted error in the server, then each under glslang
    with steps("lsp", 1 + 2 * len(sites)) as bar:
        stage("reachable lines")
        compiled = _compiled_lines(shaders)
        reachable = [(p_, n) for p_, n in sites if n in compiled.get(p_, ())]
        bar.set_total(1 + len(reachable) + len(sites))
        tick()
        stage("lsp")
        latencies, placed, missed, cold = asyncio.run(_lsp_run(shaders, reachable, args.timeout))
        stage("glslangValidator")
        g_times, g_placed = [], 0
        for k, (path, line) in enumerate(sites):
            seconds, ok = _glslang(_plant(Path(path).read_text(encoding="utf-8"), line, k), line, k)
            g_times.append(seconds)
            g_placed += ok
            tick()
    figures = {
        "edits": len(sites),
        "files": sorted({os.path.relpath(p_, shaders) for p_, _ in sites}),
        "in_reachable_code": len(reachable),
        "not_compiled_by_any_reachable_variant": [f"{os.path.relpath(p_, shaders)}:{n + 1}"
                                                  for p_, n in sites if (p_, n) not in reachable],
        "lsp_cold_open_compose_frag": cold,
        "lsp": {"placed_on_line": placed, "missed": missed, **latency_summary(latencies)},
        "glslang_single_file": {"placed_on_line": g_placed, **latency_summary(g_times)},
    }
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print(f"{len(sites)} planted errors in {', '.join(figures['files'])}; {len(reachable)} in code some "
          f"reachable variant compiles (the LSP is timed on those), not: "
          f"{', '.join(figures['not_compiled_by_any_reachable_variant']) or 'none'}")
    print(f"{'':28} {'placed':>8} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8}")
    for name, key in (("lsp (keystroke->diagnostic)", "lsp"), ("glslangValidator one file", "glslang_single_file")):
        f = figures[key]
        print(f"{name:28} {f['placed_on_line']:>8} {f.get('p50_ms', '-'):>8} {f.get('p95_ms', '-'):>8} "
              f"{f.get('max_ms', '-'):>8}")
    print(f"cold first open of compose.frag (fresh server): first diagnostics "
          f"{cold['first_diagnostics_ms']:.0f} ms, every reachable variant checked "
          f"{cold['every_reachable_variant_ms']:.0f} ms")
    return 0
