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

from benchmarks import latency_summary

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


async def _lsp_run(shaders: Path, sites, timeout: float) -> tuple[list[float], int, int]:
    from lsprotocol import types
    from pygls.lsp.client import LanguageClient
    from pygls.uris import from_fs_path

    client = LanguageClient("lsp-bench", "1")
    published: dict[str, list] = {}
    event = asyncio.Event()

    @client.feature(types.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    def _diags(params):
        published[params.uri] = (time.perf_counter(), params.diagnostics)
        event.set()

    @client.feature(types.WINDOW_LOG_MESSAGE)
    def _log(params):
        pass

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
        for k, (path, line) in enumerate(sites):
            uri = from_fs_path(path)
            original = Path(path).read_text(encoding="utf-8")
            if uri not in versions:
                versions[uri] = 1
                client.text_document_did_open(types.DidOpenTextDocumentParams(
                    types.TextDocumentItem(uri, "glsl", 1, original)))
                await until(lambda uri=uri: uri in published, 30)   # first open: cold resolve of the tree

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
    finally:
        await client.shutdown_async(None)
        client.exit(None)
        await client.stop()
    return latencies, placed, missed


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
    compiled = _compiled_lines(shaders)
    reachable = [(p_, n) for p_, n in sites if n in compiled.get(p_, ())]
    latencies, placed, missed = asyncio.run(_lsp_run(shaders, reachable, args.timeout))
    g_times, g_placed = [], 0
    for k, (path, line) in enumerate(sites):
        seconds, ok = _glslang(_plant(Path(path).read_text(encoding="utf-8"), line, k), line, k)
        g_times.append(seconds)
        g_placed += ok
    figures = {
        "edits": len(sites),
        "files": sorted({os.path.relpath(p_, shaders) for p_, _ in sites}),
        "in_reachable_code": len(reachable),
        "not_compiled_by_any_reachable_variant": [f"{os.path.relpath(p_, shaders)}:{n + 1}"
                                                  for p_, n in sites if (p_, n) not in reachable],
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
    return 0
