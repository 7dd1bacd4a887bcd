"""``shaderkit lsp``: a GLSL language server (pygls) on the build core.

Diagnostics on open, change (debounced) and save come from the real compilers, for every
program of the workspace's programs.toml whose reachable variants read the edited file, mapped
to the file and line where they belong and published per file.  Compiles run in one worker
thread (it owns the GL context); the event loop keeps answering navigation requests meanwhile
(references and hovers walk the sources in a second thread, on their own scan cache: lookups.py).
Each result carries a sequence number: an older one never replaces a newer one.

From ``initialized`` on, the compile thread resolves every program's reachable variants in the
background (the cold cost of a first analysis), one variant at a time, giving way to any
analysis as soon as one is waiting.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from urllib.parse import urlparse

from lsprotocol import types
from pygls.lsp.server import LanguageServer
from pygls.uris import from_fs_path, to_fs_path

from ..compilers import CompilerSet
from . import navigation as nav
from .findings import Finding
from .lookups import Lookups
from .overlay import MANIFEST, find_root, load_manifest_text
from .workspace import DEFAULT_CAP, Project

log = logging.getLogger("shaderkit.lsp")

SEVERITY = {"error": types.DiagnosticSeverity.Error, "warning": types.DiagnosticSeverity.Warning,
            "note": types.DiagnosticSeverity.Information, "info": types.DiagnosticSeverity.Information}


class ShaderkitLanguageServer(LanguageServer):
    def __init__(self, root: str | None = None, debounce: float = 0.15, cap: int = DEFAULT_CAP,
                 server_url: str | None = None, poll: float = 2.0):
        super().__init__("shaderkit-lsp", "0.1.0", text_document_sync_kind=types.TextDocumentSyncKind.Full)
        self.root = root
        self.server_url = server_url
        self.poll = poll
        self.remote_task: asyncio.Task | None = None
        self.debounce = debounce
        self.cap = cap
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="shaderkit-compile")
        self.compilers = CompilerSet()                  # one GL context for every project (this thread's)
        self.projects: dict[str, Project] = {}          # used in the worker thread only
        self.generation: dict[str, int] = {}            # per document path
        self.tasks: dict[str, asyncio.Task] = {}
        self.seq = itertools.count(1)
        self.owners: dict[tuple, tuple[int, list[Finding]]] = {}   # (root, owner) -> (seq, findings)
        self.published: set[str] = set()                # paths with diagnostics on the client
        self.uris: dict[str, str] = {}                  # canonical path -> the client's URI
        self.told: set[str] = set()                     # showMessage texts already shown
        self.pending = 0                                # analyses waiting for or in the compile thread
        self.closing = False                            # shutdown: the compile thread stops early
        self.warming: set[str] = set()                  # roots with a warm-up job queued or running
        # navigation (references, hovers) in its own thread, on its own scans of the buffers
        self.nav_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="shaderkit-nav")
        self.lookups = Lookups(self.uri_of)

    # -- documents -----------------------------------------------------------------------
    def path_of(self, uri: str) -> str | None:
        p = to_fs_path(uri)
        return os.path.realpath(p) if p else None

    def uri_of(self, path: str) -> str:
        return self.uris.get(path) or from_fs_path(path)

    def buffers(self) -> dict[str, str]:
        out = {}
        for uri, doc in list(self.workspace.text_documents.items()):
            p = self.path_of(uri)
            if p:
                out[p] = doc.source
        return out

    def read(self, path: str) -> str | None:
        path = os.path.realpath(path)
        for uri, doc in list(self.workspace.text_documents.items()):
            if self.path_of(uri) == path:
                return doc.source
        try:
            with open(path, "rb") as fh:
                return fh.read().decode("utf-8", "replace")
        except OSError:
            return None

    def root_for(self, path: str) -> str:
        return find_root(path, self.root) or os.path.dirname(path)

    def manifest_for(self, path: str):
        """(manifest or None, its text, roots) for navigation, parsed from the buffer or disk."""
        root = self.root_for(path)
        mpath = os.path.join(root, MANIFEST)
        text = self.read(mpath) if os.path.exists(mpath) or mpath in self.buffers() else None
        manifest = None
        if text is not None:
            try:
                manifest = load_manifest_text(mpath, text)
            except Exception:  # noqa: BLE001 - a broken manifest: navigation without axes
                manifest = None
        return manifest, text or "", [root]

    # -- reports from a running serve (--server URL) ----------------------------------------
    async def watch_remote(self) -> None:
        from ..resources import default_shader_root
        from .remote import fetch_clients, findings_from

        root = self.root or str(default_shader_root())
        loop = asyncio.get_running_loop()
        failing = False
        while True:
            try:
                clients = await loop.run_in_executor(None, fetch_clients, self.server_url)
            except Exception as err:  # noqa: BLE001 - the server may come and go
                if not failing:
                    self.window_log_message(types.LogMessageParams(
                        types.MessageType.Warning, f"shaderkit: {self.server_url}/diagnostics: {err}"))
                failing = True
            else:
                failing = False
                findings = findings_from(clients, root)
                old = self.owners.get(("remote", "clients"))
                if old is None or old[1] != findings:
                    self.owners[("remote", "clients")] = (0, findings)
                    self.publish()
            await asyncio.sleep(self.poll)

    # -- checking ------------------------------------------------------------------------
    def schedule(self, uri: str, saved: bool = False, debounce: float | None = None) -> None:
        path = self.path_of(uri)
        if path is None:
            return
        self.uris[path] = uri
        gen = self.generation[path] = self.generation.get(path, 0) + 1
        old = self.tasks.pop(path, None)
        if old is not None and not old.done():
            old.cancel()
        delay = self.debounce if debounce is None else debounce
        self.tasks[path] = asyncio.get_running_loop().create_task(self._check(path, gen, saved, delay))

    async def _check(self, path: str, gen: int, saved: bool, delay: float) -> None:
        await asyncio.sleep(delay)
        if self.generation.get(path) != gen:
            return
        root = self.root_for(path)
        seq = next(self.seq)
        buffers = self.buffers()
        loop = asyncio.get_running_loop()
        self.pending += 1   # a warm-up job gives way at its next step
        try:
            # the default variants' findings are published at once, the analysed file included
            # (an empty list tells the client it was checked)
            result = await loop.run_in_executor(self.pool, self._analyse, root, path, buffers, saved,
                                                lambda a: loop.call_soon_threadsafe(self.apply, root, seq, a, path),
                                                lambda: self.generation.get(path) != gen or self.closing)
        except Exception as err:
            log.exception("analysis of %s failed", path)
            self.window_log_message(types.LogMessageParams(types.MessageType.Error,
                                                           f"shaderkit: analysis of {path} failed: {err}"))
            return
        finally:
            self.pending -= 1
            self.warm(root)
        self.apply(root, seq, result, path)
        if path.endswith(MANIFEST):   # every open file's programs may have changed
            for other in list(self.generation):
                if other != path and self.root_for(other) == root and other in self.buffers():
                    self.schedule(self.uri_of(other))

    def _analyse(self, root: str, path: str, buffers: dict, saved: bool, partial, stop):
        """In the compile thread.  ``partial`` gets a copy of the default variants' findings."""
        project = self.projects.get(root)
        if project is None:
            project = self.projects[root] = Project(root, cap=self.cap, compilers=self.compilers)

        def early(a):
            partial(replace(a, owners={k: list(v) for k, v in a.owners.items()}, logs=[]))

        return project.analyse(path, buffers, saved=saved, partial=early, stop=stop)

    # -- the warm-up -------------------------------------------------------------------
    def warm(self, root: str) -> None:
        """Queue a warm-up job for ``root`` (unless one is queued, it is done, or an analysis waits)."""
        project = self.projects.get(root)
        if root in self.warming or self.pending or self.closing or (project is not None and project.warm_complete):
            return
        self.warming.add(root)
        loop = asyncio.get_running_loop()
        future = loop.run_in_executor(self.pool, self._warm, root, self.buffers())

        def done(f):
            self.warming.discard(root)
            if f.cancelled() or f.exception() is not None:
                if not f.cancelled():
                    log.warning("warm-up of %s failed: %s", root, f.exception())
                return
            if not f.result():   # interrupted by an analysis: go on once it is done
                self.warm(root)

        future.add_done_callback(done)

    def _warm(self, root: str, buffers: dict) -> bool:
        project = self.projects.get(root)
        if project is None:
            project = self.projects[root] = Project(root, cap=self.cap, compilers=self.compilers)
        return project.warm(buffers, lambda: self.pending > 0 or self.closing)

    def warm_roots(self, params: types.InitializeParams | None) -> list[str]:
        """Where to warm up: ``--root``; else the client's workspace folders (or root URI) that
        hold a programs.toml, or whose direct subfolders do."""
        if self.root:
            return [os.path.realpath(self.root)]
        folders = []
        if params is not None:
            folders = [f.uri for f in params.workspace_folders or ()] or \
                      ([params.root_uri] if params.root_uri else []) or \
                      ([from_fs_path(params.root_path)] if params.root_path else [])
        found = []
        for uri in folders:
            if urlparse(uri).scheme != "file":
                continue
            folder = to_fs_path(uri)
            if not folder or not os.path.isdir(folder):
                continue
            if os.path.isfile(os.path.join(folder, MANIFEST)):
                found.append(os.path.realpath(folder))
                continue
            try:
                subs = sorted(e.path for e in os.scandir(folder) if e.is_dir() and not e.name.startswith("."))
            except OSError:
                continue
            found += [os.path.realpath(d) for d in subs if os.path.isfile(os.path.join(d, MANIFEST))][:2]
        return list(dict.fromkeys(found))[:4]

    def apply(self, root: str, seq: int, result, path: str | None = None) -> None:
        """Take an analysis's findings (unless newer ones are there) and publish; ``path``, the
        analysed file, is published even when it has none (the client learns it was checked)."""
        for text in result.unavailable:
            if text not in self.told:
                self.told.add(text)
                self.window_show_message(types.ShowMessageParams(
                    types.MessageType.Error, f"shaderkit: a compiler is unavailable, only preprocessing "
                                             f"errors are shown: {text}"))
        if result.reset:
            for key in [k for k in self.owners if k[0] == root and k[1] not in result.owners]:
                del self.owners[key]
        for owner, findings in result.owners.items():
            old = self.owners.get((root, owner))
            if old is not None and old[0] > seq:
                continue   # a newer result is already there
            self.owners[(root, owner)] = (seq, findings)
        self.publish({path} if path else set())
        for line in result.logs:   # after the diagnostics: "checked FILE" comes last
            self.window_log_message(types.LogMessageParams(types.MessageType.Info, f"shaderkit: {line}"))

    def publish(self, force: set = frozenset()) -> None:
        groups: dict[str, dict[tuple, Finding]] = {}
        for _, findings in self.owners.values():
            for f in findings:
                merged = groups.setdefault(f.path, {})
                key = f.group_key()
                if key in merged:
                    merged[key].contexts += [c for c in f.contexts if c not in merged[key].contexts]
                else:
                    merged[key] = Finding(f.path, f.line, f.column, f.severity, f.message, list(f.contexts),
                                          f.related, f.source_line)
        paths = set(groups) | self.published | set(force)
        for path in sorted(paths):
            diags = [self.to_lsp(f) for f in groups.get(path, {}).values()]
            self.text_document_publish_diagnostics(types.PublishDiagnosticsParams(self.uri_of(path), diags))
        self.published = {p for p, g in groups.items() if g}

    def to_lsp(self, f: Finding) -> types.Diagnostic:
        line = max(f.line - 1, 0)
        text = f.source_line if f.source_line is not None else (self.read_line(f.path, line) or "")
        if f.column:
            start = f.column - 1
            m = nav.WORD.match(text, start)
            end = m.end() if m else start + 1
        else:
            start, end = 0, max(len(text), 1)
        msg = f.message
        if f.contexts:
            more = len(f.contexts) - 1
            msg += f" (in {f.contexts[0]}" + (f"; and {more} more" if more else "") + ")"
        related = [types.DiagnosticRelatedInformation(
            types.Location(self.uri_of(os.path.realpath(p)) if not p.startswith("<") else from_fs_path(p),
                           types.Range(types.Position(max(n - 1, 0), 0), types.Position(max(n - 1, 0), 0))),
            what) for p, n, what in f.related]
        related += [types.DiagnosticRelatedInformation(
            types.Location(self.uri_of(f.path), types.Range(types.Position(line, start), types.Position(line, end))),
            f"also in {c}") for c in f.contexts[1:8]]
        return types.Diagnostic(types.Range(types.Position(line, start), types.Position(line, end)), msg,
                                severity=SEVERITY.get(f.severity, types.DiagnosticSeverity.Error),
                                source="shaderkit", related_information=related or None)

    def read_line(self, path: str, line: int) -> str | None:
        text = self.read(path)
        if text is None:
            return None
        lines = text.split("\n")
        return lines[line] if 0 <= line < len(lines) else None


def create_server(root: str | None = None, debounce: float = 0.15, cap: int = DEFAULT_CAP,
                  server_url: str | None = None, poll: float = 2.0) -> ShaderkitLanguageServer:
    server = ShaderkitLanguageServer(root, debounce, cap, server_url, poll)

    @server.feature(types.INITIALIZE)
    def initialize(ls: ShaderkitLanguageServer, params: types.InitializeParams):
        ls.init_params = params

    @server.feature(types.INITIALIZED)
    async def initialized(ls: ShaderkitLanguageServer, params: types.InitializedParams):
        if ls.server_url and ls.remote_task is None:
            ls.remote_task = asyncio.get_running_loop().create_task(ls.watch_remote())
        for folder in ls.warm_roots(getattr(ls, "init_params", None)):
            ls.warm(folder)

    @server.feature(types.SHUTDOWN)
    def shutdown(ls: ShaderkitLanguageServer, params):
        ls.closing = True   # a warm-up or analysis in the compile thread stops at its next step

    @server.feature(types.TEXT_DOCUMENT_DID_OPEN)
    async def did_open(ls: ShaderkitLanguageServer, params: types.DidOpenTextDocumentParams):
        ls.schedule(params.text_document.uri, debounce=0)   # no keystrokes to wait for

    @server.feature(types.TEXT_DOCUMENT_DID_CHANGE)
    async def did_change(ls: ShaderkitLanguageServer, params: types.DidChangeTextDocumentParams):
        ls.schedule(params.text_document.uri)

    @server.feature(types.TEXT_DOCUMENT_DID_SAVE)
    async def did_save(ls: ShaderkitLanguageServer, params: types.DidSaveTextDocumentParams):
        ls.schedule(params.text_document.uri, saved=True)

    @server.feature(types.TEXT_DOCUMENT_DID_CLOSE)
    async def did_close(ls: ShaderkitLanguageServer, params: types.DidCloseTextDocumentParams):
        # the file is the disk's again: recheck what reads it
        ls.schedule(params.text_document.uri, saved=True)

    @server.feature(types.TEXT_DOCUMENT_DEFINITION)
    def definition(ls: ShaderkitLanguageServer, params: types.DefinitionParams):
        path = ls.path_of(params.text_document.uri)
        text = ls.read(path) if path else None
        if text is None:
            return None
        pos = params.position
        manifest, mtext, roots = ls.manifest_for(path)
        ref = nav.include_at(text, pos.line, pos.character)
        if ref is not None:   # anywhere on an #include line: its target
            target = nav.resolve_include(ref, path, roots)
            if target is None:
                return None
            return [types.Location(ls.uri_of(target), types.Range(types.Position(0, 0), types.Position(0, 0)))]
        word = nav.word_at(text, pos.line, pos.character)
        if word is None:
            return None
        places = nav.definitions(word, path, ls.read, roots, manifest, mtext)
        return [types.Location(ls.uri_of(p.path), types.Range(types.Position(p.line, p.start),
                                                              types.Position(p.line, p.end)))
                for p in places] or None

    @server.feature(types.TEXT_DOCUMENT_HOVER)
    async def hover(ls: ShaderkitLanguageServer, params: types.HoverParams):
        path = ls.path_of(params.text_document.uri)
        if path is None or ls.read(path) is None:
            return None
        manifest, _, roots = ls.manifest_for(path)
        pos = params.position
        body = await asyncio.get_running_loop().run_in_executor(
            ls.nav_pool, ls.lookups.hover, path, pos.line, pos.character, ls.buffers(), manifest, roots)
        if body is None:
            return None
        return types.Hover(types.MarkupContent(types.MarkupKind.Markdown, body))

    @server.feature(types.TEXT_DOCUMENT_REFERENCES)
    async def references(ls: ShaderkitLanguageServer, params: types.ReferenceParams):
        path = ls.path_of(params.text_document.uri)
        if path is None or ls.read(path) is None:
            return None
        manifest, mtext, roots = ls.manifest_for(path)
        found = await asyncio.get_running_loop().run_in_executor(
            ls.nav_pool, ls.lookups.references, path, params.position.line, ls.buffers(), manifest, mtext, roots)
        return found or None

    @server.feature(types.TEXT_DOCUMENT_DOCUMENT_LINK)
    def document_link(ls: ShaderkitLanguageServer, params: types.DocumentLinkParams):
        path = ls.path_of(params.text_document.uri)
        text = ls.read(path) if path else None
        if text is None:
            return []
        _, _, roots = ls.manifest_for(path)
        out = []
        for ref in nav.includes(text):
            target = nav.resolve_include(ref, path, roots)
            if target is not None:
                out.append(types.DocumentLink(types.Range(types.Position(ref.line, ref.start),
                                                          types.Position(ref.line, ref.end)),
                                              target=ls.uri_of(target), tooltip=target))
        return out

    return server
