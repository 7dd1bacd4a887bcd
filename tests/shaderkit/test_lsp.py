"""``shaderkit lsp`` end to end: a real LSP client (pygls) talks to ``python cli.py lsp`` over stdio."""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pygls")

from lsprotocol import types
from pygls.lsp.client import LanguageClient
from pygls.uris import from_fs_path

ROOT = Path(__file__).resolve().parents[2]
EXTRA: list[str] = []

MANIFEST = """\
targets = ["gl330"]

[axes.QUALITY]
values = [0, 1, 2]
default = 1
doc = "how good it looks"

[sets.look.high]
axes = { QUALITY = 2 }

[programs.main]
vertex = "main.vert"
fragment = "main.frag"
axes = ["QUALITY"]
"""
VERT = "#version 330\nvoid main() { gl_Position = vec4(0.0); }\n"
FRAG = """\
#version 330
#include "lib.glsl"
#define GAIN 2.0
out vec4 color;
void main() { color = vec4(shade() * GAIN * float(QUALITY)); }
"""
LIB = "float shade() {\n    return 0.5;\n}\n"
LIB_BROKEN = "float shade() {\n    return 0.5 + missing_value;\n}\n"


def _project(tmp_path: Path, manifest: str = MANIFEST) -> Path:
    (tmp_path / "programs.toml").write_text(manifest)
    (tmp_path / "main.vert").write_text(VERT)
    (tmp_path / "main.frag").write_text(FRAG)
    (tmp_path / "lib.glsl").write_text(LIB)
    return tmp_path


class Client:
    """A pygls client on ``cli.py lsp`` that records published diagnostics and messages."""

    def __init__(self):
        self.lc = LanguageClient("shaderkit-test", "1")
        self.diagnostics: dict[str, list] = {}
        self.messages: list[str] = []
        self.events: list[tuple[str, str]] = []   # ("diagnostics", uri) / ("log", message), in order
        self.changed = asyncio.Event()

        @self.lc.feature(types.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
        def _diags(params):
            self.diagnostics[params.uri] = params.diagnostics
            self.events.append(("diagnostics", params.uri))
            self.changed.set()

        @self.lc.feature(types.WINDOW_SHOW_MESSAGE)
        def _show(params):
            self.messages.append(params.message)

        @self.lc.feature(types.WINDOW_LOG_MESSAGE)
        def _log(params):
            self.messages.append(params.message)
            self.events.append(("log", params.message))
            self.changed.set()

    async def start(self, root: Path, **kwargs):
        await self.lc.start_io(sys.executable, "cli.py", "lsp", "--debounce-ms", "50", *EXTRA, cwd=str(ROOT),
                               **kwargs)
        await self.lc.initialize_async(types.InitializeParams(
            capabilities=types.ClientCapabilities(), root_uri=from_fs_path(str(root)),
            workspace_folders=[types.WorkspaceFolder(from_fs_path(str(root)), "project")]))
        self.lc.initialized(types.InitializedParams())

    def open(self, path: Path, text: str | None = None, version: int = 1):
        uri = from_fs_path(str(path))
        self.lc.text_document_did_open(types.DidOpenTextDocumentParams(types.TextDocumentItem(
            uri, "glsl", version, path.read_text() if text is None else text)))
        return uri

    def change(self, uri: str, text: str, version: int):
        self.lc.text_document_did_change(types.DidChangeTextDocumentParams(
            types.VersionedTextDocumentIdentifier(version, uri),
            [types.TextDocumentContentChangeWholeDocument(text)]))

    async def wait_for(self, predicate, timeout: float = 20.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"timed out; diagnostics {self.diagnostics}, messages {self.messages}")
            self.changed.clear()
            try:
                await asyncio.wait_for(self.changed.wait(), min(remaining, 0.5))
            except TimeoutError:
                pass

    async def stop(self):
        try:
            await asyncio.wait_for(self.lc.shutdown_async(None), 10)
            self.lc.exit(None)
        finally:
            await self.lc.stop()


def _errors(diags):
    return [d for d in diags or () if d.severity == types.DiagnosticSeverity.Error]


def test_unsaved_error_in_an_include_is_published_where_it_belongs_and_clears(tmp_path, gl_context,
                                                                                  glslang_validator):
    root = _project(tmp_path)
    lib_uri = from_fs_path(str(root / "lib.glsl"))

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            uri = c.open(root / "lib.glsl", LIB_BROKEN)   # unsaved text: the disk's file is fine
            assert uri == lib_uri
            started = time.monotonic()
            await c.wait_for(lambda: _errors(c.diagnostics.get(lib_uri)))
            assert time.monotonic() - started < 15
            errs = _errors(c.diagnostics[lib_uri])
            first = next(d for d in errs if "missing_value" in d.message)
            assert (first.range.start.line, first.range.start.character) == (1, 17)
            assert first.range.end.character == 17 + len("missing_value")
            assert "(in program main, variant default, target gl330" in first.message
            chain = [(r.location.uri, r.location.range.start.line) for r in first.related_information]
            assert (from_fs_path(str(root / "main.frag")), 1) in chain
            # nothing lands in main.frag: the error belongs to the included file
            assert not _errors(c.diagnostics.get(from_fs_path(str(root / "main.frag"))))

            c.change(lib_uri, LIB, 2)
            await c.wait_for(lambda: not _errors(c.diagnostics.get(lib_uri)))
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_navigation_includes_macros_and_axis_hover(tmp_path):
    root = _project(tmp_path)
    frag = root / "main.frag"
    frag_uri = from_fs_path(str(frag))

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            c.open(frag)
            doc = types.TextDocumentIdentifier(frag_uri)
            where = await c.lc.text_document_definition_async(
                types.DefinitionParams(doc, types.Position(1, 12)))
            assert [loc.uri for loc in where] == [from_fs_path(str(root / "lib.glsl"))]

            gain_col = FRAG.splitlines()[4].index("GAIN") + 1
            where = await c.lc.text_document_definition_async(
                types.DefinitionParams(doc, types.Position(4, gain_col)))
            assert [(loc.uri, loc.range.start.line, loc.range.start.character) for loc in where] == \
                [(frag_uri, 2, 8)]

            q_col = FRAG.splitlines()[4].index("QUALITY") + 2
            where = await c.lc.text_document_definition_async(
                types.DefinitionParams(doc, types.Position(4, q_col)))
            assert [(loc.uri, loc.range.start.line) for loc in where] == \
                [(from_fs_path(str(root / "programs.toml")), 2)]

            hover = await c.lc.text_document_hover_async(types.HoverParams(doc, types.Position(4, q_col)))
            text = hover.contents.value
            assert "values [0, 1, 2]" in text and "default 1" in text and "how good it looks" in text
            assert "`look.high`: QUALITY = 2" in text

            links = await c.lc.text_document_document_link_async(types.DocumentLinkParams(doc))
            assert [(l.range.start.line, l.target) for l in links] == [(1, from_fs_path(str(root / "lib.glsl")))]
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_broken_manifest_gives_one_diagnostic_at_its_line_and_bad_files_do_not_crash(tmp_path):
    root = _project(tmp_path, MANIFEST.replace('default = 1\n', 'default = = 1\n'))
    manifest_uri = from_fs_path(str(root / "programs.toml"))
    (root / "latin1.glsl").write_bytes(b"// caf\xe9\nfloat x() { return 1.0; }\n")
    (root / "stray.frag").write_bytes(b'#version 330\n#include "latin1.glsl"\nvoid main() {}\n')

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            c.open(root / "main.frag")
            await c.wait_for(lambda: c.diagnostics.get(manifest_uri))
            diags = c.diagnostics[manifest_uri]
            assert len(diags) == 1
            assert diags[0].range.start.line == 4 and "malformed TOML" in diags[0].message

            # a stage file whose include is not UTF-8: the decode error, at its byte
            stray = c.open(root / "stray.frag")
            latin = from_fs_path(str(root / "latin1.glsl"))
            await c.wait_for(lambda: _errors(c.diagnostics.get(latin)) and stray in c.diagnostics)
            err = _errors(c.diagnostics[latin])[0]
            assert "not valid UTF-8" in err.message and err.range.start.line == 0
            assert [d.severity for d in c.diagnostics[stray]] == [types.DiagnosticSeverity.Information]

            # the manifest fixed in the editor (unsaved): its diagnostic clears
            c.open(root / "programs.toml", MANIFEST)
            await c.wait_for(lambda: not c.diagnostics.get(manifest_uri))
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_a_missing_compiler_is_one_message_and_preprocess_errors_still_show(tmp_path):
    root = _project(tmp_path, MANIFEST.replace('targets = ["gl330"]', 'targets = ["es300"]'))
    (root / "main.vert").write_text(VERT.replace("330", "300 es"))
    frag = FRAG.replace("#version 330", "#version 300 es\nprecision mediump float;")
    env = dict(os.environ, PATH=str(tmp_path / "no-bin"))   # no glslangValidator on it

    async def scenario():
        c = Client()
        await c.start(root, env=env)
        try:
            uri = c.open(root / "main.frag", frag)
            await c.wait_for(lambda: any("unavailable" in m for m in c.messages))
            c.change(uri, frag.replace('"lib.glsl"', '"nowhere.glsl"'), 2)
            await c.wait_for(lambda: _errors(c.diagnostics.get(uri)))
            err = _errors(c.diagnostics[uri])[0]
            assert err.range.start.line == 2 and "nowhere.glsl" in err.message
            assert sum("unavailable" in m for m in c.messages) == 1
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_reports_posted_to_a_running_serve_show_at_their_lines_marked_with_the_client(tmp_path):
    import json
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    root = _project(tmp_path)
    page = {"revision": 3, "epoch": "e", "clients_total": 1, "offset": 0, "next": None, "clients": [{
        "client": "pixel-7", "vendor": "ARM", "renderer": "Mali-G710", "reports": [{
            "client": "pixel-7", "revision": 3, "program": "main", "variant": "QUALITY=1", "target": "es300",
            "renderer": "Mali-G710", "received": 1.0, "diagnostics": [{
                "severity": "error", "message": "'shade' : no matching overloaded function found",
                "path": "lib.glsl", "line": 2, "column": 5, "included_from": [{"path": "main.frag", "line": 2}],
                "source_text": "    return 0.5;"}]}]}]}

    class Serve(BaseHTTPRequestHandler):
        def do_GET(self):
            body = json.dumps(page).encode()
            self.send_response(200 if self.path.startswith("/diagnostics") else 404)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Serve)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    lib_uri = from_fs_path(str(root / "lib.glsl"))

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            c.open(root / "main.frag")
            await c.wait_for(lambda: any("[pixel-7]" in d.message for d in c.diagnostics.get(lib_uri, ())))
            d = next(d for d in c.diagnostics[lib_uri] if "[pixel-7]" in d.message)
            assert (d.range.start.line, d.range.start.character) == (1, 4)
            assert "reported by pixel-7 (Mali-G710): program main, variant QUALITY=1, target es300" in d.message
        finally:
            await c.stop()

    EXTRA[:] = ["--server", f"http://127.0.0.1:{httpd.server_address[1]}", "--root", str(root), "--poll-s", "0.2"]
    try:
        asyncio.run(scenario())
    finally:
        EXTRA[:] = []
        httpd.shutdown()
        httpd.server_close()


# -- issue 19 leftovers: references of include files, branches per variant set, the cold path --
GRAPH_MANIFEST = """\
targets = ["gl330", "es300"]

[axes.QUALITY]
values = [0, 1, 2]
default = 1

[axes.MODE]
values = [0, 1]
default = 0

[toggles]
MODE = "all"

[sets.look.high]
axes = { QUALITY = 2 }

[sets.look.low]
axes = { QUALITY = 0 }

[programs.main]
vertex = "screen.vert"
fragment = "main.frag"
axes = ["QUALITY", "MODE"]

[programs.other]
vertex = "screen.vert"
fragment = "other.frag"
axes = ["QUALITY"]

[programs.plain]
vertex = "screen.vert"
fragment = "plain.frag"
"""
# no #version: each target's own (gl330, es300) is injected, so GL_ES differs per target
ES = "#ifdef GL_ES\nprecision mediump float;\n#endif\n"
GRAPH_FILES = {
    "screen.vert": "void main() { gl_Position = vec4(0.0); }\n",
    "main.frag": ES + """\
out vec4 color;
#include "lib.glsl"
#if QUALITY == 2
float q() { return 2.0; }
#elif QUALITY == 0
float q() { return 0.0; }
#else
float q() { return 1.0; }
#endif
#define SHARP 1
#if SHARP
float s() { return 1.0; }
#endif
#if MODE == 1
float m() { return 1.0; }
#endif
void main() { color = vec4(shade() * q() * s()); }
""",
    "lib.glsl": '#include "util.glsl"\nfloat shade() {\n    return util();\n}\n',
    "util.glsl": "float util() { return 0.5; }\n",
    # an #include inside a comment is none (the build core's scan), one under an #if is one
    "other.frag": ES + """\
out vec4 color;
/*
#include "lib.glsl"
*/
// #include "lib.glsl"
#if QUALITY == 2
#include "lib.glsl"
#endif
void main() { color = vec4(1.0); }
""",
    "plain.frag": ES + "out vec4 color;\nvoid main() { color = vec4(0.0); }\n",
}


def _graph_project(tmp_path: Path) -> Path:
    (tmp_path / "programs.toml").write_text(GRAPH_MANIFEST)
    for name, text in GRAPH_FILES.items():
        (tmp_path / name).write_text(text)
    return tmp_path


def _manifest_line(text: str) -> int:
    return GRAPH_MANIFEST.splitlines().index(text)


def _line(name: str, text: str) -> int:
    """The 0-based line of ``name`` that starts with ``text`` (the last one)."""
    return max(n for n, line in enumerate(GRAPH_FILES[name].splitlines()) if line.startswith(text))


def test_references_of_an_include_file_list_its_includes_and_the_programs_that_reach_it(tmp_path):
    root = _graph_project(tmp_path)
    uri = {name: from_fs_path(str(root / name)) for name in (*GRAPH_FILES, "programs.toml")}

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            for name in ("main.frag", "lib.glsl", "util.glsl"):
                c.open(root / name)

            async def refs(name, line, character=0):
                found = await c.lc.text_document_references_async(types.ReferenceParams(
                    context=types.ReferenceContext(include_declaration=True),
                    text_document=types.TextDocumentIdentifier(uri[name]), position=types.Position(line, character)))
                return [(l.uri, l.range.start.line, l.range.start.character, l.range.end.character)
                        for l in found or ()]

            inc = _line("main.frag", '#include "lib.glsl"')
            col = GRAPH_FILES["main.frag"].splitlines()[inc].index("lib.glsl")
            lib_sites = [(uri["main.frag"], inc, col, col + len("lib.glsl")),   # not the commented ones:
                         (uri["other.frag"], _line("other.frag", '#include "lib.glsl"'), col, col + len("lib.glsl"))]
            programs = [(uri["programs.toml"], _manifest_line("[programs.main]")),
                        (uri["programs.toml"], _manifest_line("[programs.other]"))]
            on_include = await refs("main.frag", inc, 3)   # anywhere on the #include line: its file
            assert on_include[:2] == lib_sites
            assert [r[:2] for r in on_include[2:]] == programs      # plain does not reach lib.glsl
            assert await refs("lib.glsl", 2, 8) == on_include       # anywhere in the included file
            # transitively: util.glsl is included by lib.glsl, which main and other include
            in_util = await refs("util.glsl", 0, 5)
            assert in_util[0][:2] == (uri["lib.glsl"], 0) and [r[:2] for r in in_util[1:]] == programs
            # a stage file: the manifest line naming it
            assert [r[:2] for r in await refs("main.frag", inc + 2)] == \
                [(uri["programs.toml"], _manifest_line('fragment = "main.frag"'))]

            hover = await c.lc.text_document_hover_async(types.HoverParams(
                types.TextDocumentIdentifier(uri["lib.glsl"]), types.Position(0, 12)))
            text = hover.contents.value
            assert "`util.glsl`" in text and "Included by 1 `#include` line" in text and "- lib.glsl:1" in text
            assert f"**main** (fragment): main.frag:{inc + 1} \u2192 lib.glsl:1 \u2192 util.glsl" in text
            other_inc = _line("other.frag", '#include "lib.glsl"') + 1
            assert f"**other** (fragment): other.frag:{other_inc} \u2192 lib.glsl:1 \u2192 util.glsl" in text
            assert "plain" not in text
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_hover_on_a_conditional_tells_the_branch_per_variant_set_and_toggle(tmp_path):
    root = _graph_project(tmp_path)
    main = from_fs_path(str(root / "main.frag"))

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            c.open(root / "main.frag")

            async def hover(line, character=1, uri=main):
                h = await c.lc.text_document_hover_async(types.HoverParams(
                    types.TextDocumentIdentifier(uri), types.Position(line, character)))
                return h.contents.value if h else None

            q = _line("main.frag", "#if QUALITY == 2")   # #if QUALITY == 2 / #elif QUALITY == 0 / #else
            text = await hover(q)
            assert "Reads the axis QUALITY" in text
            assert "*program main, targets gl330, es300*" in text
            assert f"- `look.high`: `#if` branch (line {q + 1})" in text
            assert f"- `look.low`: `#elif` branch (line {q + 3})" in text
            assert f"- no look set: `#else` branch (line {q + 5})" in text
            assert await hover(q + 2) == text and await hover(q + 6) == text   # the #elif, the #endif

            sharp = _line("main.frag", "#if SHARP")   # a source macro, no axis
            text = await hover(sharp)
            assert "Reads no variant axis: decided the same for every variant:" in text
            assert f"- every variant: `#if` branch (line {sharp + 1})" in text

            mode = _line("main.frag", "#if MODE == 1")   # a toggle
            text = await hover(mode)
            assert f"- MODE = 0 (toggle): no branch (skips to `#endif`, line {mode + 3})" in text
            assert f"- MODE = 1 (toggle): `#if` branch (line {mode + 1})" in text

            text = await hover(0)  # #ifdef GL_ES: decided per target, the same in every variant
            assert "Reads no variant axis" in text and "(of each program and target)" in text
            gl, es = text.index("target gl330*"), text.index("target es300*")
            assert "no branch" in text[gl:es] and "`#ifdef` branch (line 1)" in text[es:]

            # on an axis name, the axis's own hover follows the branches
            text = await hover(q, GRAPH_FILES["main.frag"].splitlines()[q].index("QUALITY") + 1)
            assert "`look.high`: `#if` branch" in text and "variant axis (injected define)" in text

            # the other program reaches lib.glsl only under its own #if
            other = from_fs_path(str(root / "other.frag"))
            c.open(root / "other.frag")
            oq = _line("other.frag", "#if QUALITY == 2")
            text = await hover(oq, uri=other)
            assert "*program other, targets gl330, es300*" in text
            assert f"`look.high`: `#if` branch (line {oq + 1})" in text
            assert f"no look set, `look.low`: no branch (skips to `#endif`, line {oq + 3})" in text
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_first_open_publishes_the_default_variants_at_once_and_logs_the_full_check(tmp_path, gl_context,
                                                                                     glslang_validator):
    """The cold path: the default variants' diagnostics (an empty list when clean) come before the
    other variants are resolved; an include only a variant set reaches is still checked."""
    root = _graph_project(tmp_path)
    main, util = from_fs_path(str(root / "main.frag")), from_fs_path(str(root / "util.glsl"))

    async def scenario():
        c = Client()
        await c.start(root)
        try:
            c.open(root / "main.frag")
            await c.wait_for(lambda: any("checked main.frag" in m for m in c.messages))
            first = c.events.index(("diagnostics", main))
            done = next(k for k, e in enumerate(c.events) if e[0] == "log" and "checked main.frag" in e[1])
            assert first < done and not _errors(c.diagnostics[main])
            assert "of 1 program compiled" in c.events[done][1]   # main only: plain cannot read it

            # an unsaved error in a file that only QUALITY=2 (the look.high set) includes from other.frag,
            # and every variant from main.frag
            c.open(root / "util.glsl", "float util() { return 0.5 + util_missing; }\n")
            await c.wait_for(lambda: any("util_missing" in d.message for d in _errors(c.diagnostics.get(util))))
            await c.wait_for(lambda: any("checked util.glsl" in m for m in c.messages))
            contexts = " ".join(d.message + " " + " ".join(r.message for r in d.related_information or ())
                                for d in _errors(c.diagnostics[util]))
            assert "program main" in contexts and "program other, variant QUALITY=2" in contexts
        finally:
            await c.stop()

    asyncio.run(scenario())


def test_warm_up_resolves_every_reachable_variant_and_gives_way(tmp_path):
    from shaderkit.errors import CompilerUnavailableError
    from shaderkit.lsp.workspace import Project

    class NoGL:
        def mesa(self):
            raise CompilerUnavailableError("no GL here")

    root = _graph_project(tmp_path)
    project = Project(str(root), compilers=NoGL())
    assert project.warm({}, stop=lambda: True) is False and not project.warm_complete
    assert project.warm({}, stop=lambda: False) is True and project.warm_complete
    units = len(project.resolver.units)
    assert units > 0
    # opening (and closing) a file as it is on disk keeps what was resolved
    path = os.path.realpath(root / "util.glsl")
    project.sync({path: GRAPH_FILES["util.glsl"]})
    project.sync({})
    assert len(project.resolver.units) == units
    # changed on disk behind the server's back, then opened: what the old text gave goes
    new = "float util() { return 0.25; }\n"
    (root / "util.glsl").write_text(new)
    project.sync({path: new})
    assert len(project.resolver.units) < units
    assert project._candidates(path) == {"main", "other"}


def test_an_angle_log_posted_to_a_real_serve_shows_in_the_included_file(tmp_path):
    """``--server`` against ``cli.py serve`` on loopback: a browser's ANGLE log (its recorded
    format) posted for the served es300 text lands in the included file, marked with the client."""
    import json
    import re
    import subprocess
    import urllib.request

    from tests.server.live_support import stage_hash, write_project

    root = write_project(tmp_path / "shaders")
    (root / "lib" / "leaf.glsl").write_text("#pragma once\n// leaf\nfloat leaf() { return undeclared_thing; }\n")
    log_path = tmp_path / "serve.log"
    with open(log_path, "w") as log:
        serve = subprocess.Popen([sys.executable, "cli.py", "serve", "--root", str(root), "--port", "0",
                                  "--variants", "defaults"], cwd=str(ROOT), stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline, url = time.monotonic() + 60, None
        while url is None and time.monotonic() < deadline and serve.poll() is None:
            found = re.search(r"(http://127\.0\.0\.1:\d+)/", log_path.read_text())
            url = found and found.group(1)
            time.sleep(0.05)
        assert url, log_path.read_text()
        doc = json.loads(urllib.request.urlopen(url + "/manifest.json", timeout=10).read())
        text = urllib.request.urlopen(f"{url}/blob/{stage_hash(doc)}", timeout=10).read().decode()
        n = next(k for k, line in enumerate(text.split("\n"), 1) if "undeclared_thing" in line)
        report = {"client": "chromium-angle", "revision": doc["revision"], "program": "main", "target": "es300",
                  "variant": "FOG=0,MODE=0", "stage": "fragment",
                  "vendor": "Google Inc. (Google)",
                  "renderer": "ANGLE (Google, Vulkan 1.3.0 (SwiftShader Device (Subzero)), SwiftShader driver)",
                  "log": f"ERROR: 0:{n}: 'undeclared_thing' : undeclared identifier\n"
                         f"ERROR: 0:{n}: 'return' : function return is not matching type:\n"}
        req = urllib.request.Request(url + "/diagnostics", data=json.dumps(report).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
        mapped = json.loads(urllib.request.urlopen(req, timeout=10).read())
        assert mapped["diagnostics"][0]["location"].startswith("lib/leaf.glsl:3")
        leaf_uri = from_fs_path(str(root / "lib" / "leaf.glsl"))

        async def scenario():
            c = Client()
            await c.start(root)
            try:
                c.open(root / "main.frag")
                await c.wait_for(lambda: any("[chromium-angle]" in d.message for d in c.diagnostics.get(leaf_uri, ())))
                d = next(d for d in c.diagnostics[leaf_uri] if "[chromium-angle]" in d.message)
                assert d.range.start.line == 2 and "undeclared_thing" in d.message
                assert "program main, variant FOG=0,MODE=0, target es300" in d.message
            finally:
                await c.stop()

        EXTRA[:] = ["--server", url, "--root", str(root), "--poll-s", "0.2"]
        try:
            asyncio.run(scenario())
        finally:
            EXTRA[:] = []
    finally:
        serve.terminate()
        try:
            serve.wait(timeout=10)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.wait()
