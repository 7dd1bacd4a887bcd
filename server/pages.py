"""The server's pages: the status page, /live (the WebGL2 compile check) and /view (the WebGL2
renderer and its ES modules)."""

from __future__ import annotations

import hashlib
import os
import re
import time

from aiohttp import web

from shaderkit.bundle import program_targets

from . import keys
from .build import render_diagnostic
from .http import etag_matches, fail, not_modified

REVALIDATE = "no-cache"
STATUS_CLIENTS, STATUS_REPORTS = 16, 8     # what the status page lists (the rest: /diagnostics)


# -- the status page ----------------------------------------------------------------------------
async def status_page(request: web.Request) -> web.StreamResponse:
    app = request.app
    store, reloader = app[keys.store], app[keys.reloader]
    cur = store.current
    programs = [{"name": name, "stages": entry["stages"], "axes": list(entry["axes"]),
                 "variants": max(program_targets(entry).values(), default=0),
                 "targets": list(program_targets(entry))}
                for name, entry in sorted(cur.programs.items())]
    html = app[keys.templates].get_template("status.html.j2").render(
        revision=cur, epoch=store.epoch, programs=programs, root=cur.snapshot.root or app[keys.config].root,
        errors=[dict(d, rendered=render_diagnostic(d)) for d in store.errors],
        status=store.status, reloader=reloader, now=time.time(),
        connections=app[keys.connections].summary(), limits=app[keys.config],
        clients=app[keys.diagnostics].summary(STATUS_CLIENTS, STATUS_REPORTS),
        clients_total=len(app[keys.diagnostics].clients), render=render_diagnostic)
    return web.Response(text=html, content_type="text/html", headers={
        "Cache-Control": "no-store",
        "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "
                                   "script-src 'unsafe-inline'; connect-src 'self'"})


async def live_page(request: web.Request) -> web.StreamResponse:
    """The browser client: compiles every program in WebGL2, posts its logs, follows /events."""
    html = request.app[keys.templates].get_template("live.html.j2").render(epoch=request.app[keys.store].epoch)
    return web.Response(text=html, content_type="text/html", headers={
        "Cache-Control": "no-store",
        "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "   # 'self': /view/variants.js
                                   "script-src 'self' 'unsafe-inline'; connect-src 'self'"})


# -- the WebGL2 renderer (/view) ----------------------------------------------------------------
VIEW_STATIC = os.path.join(os.path.dirname(__file__), "static", "view")
_VIEW_SCRIPT = re.compile(r"[a-z][a-z0-9_]*\.js")
_VIEW_CSP = ("default-src 'none'; style-src 'unsafe-inline'; script-src 'self'; connect-src 'self'")


async def view_page(request: web.Request) -> web.StreamResponse:
    """The renderer: ES modules from /view/*.js draw the served shaders over GET /tiles/."""
    html = request.app[keys.templates].get_template("view.html.j2").render(epoch=request.app[keys.store].epoch)
    return web.Response(text=html, content_type="text/html", headers={
        "Cache-Control": "no-store", "Content-Security-Policy": _VIEW_CSP})


def _read_view_script(name: str) -> tuple[bytes, str] | None:
    """A few KiB of the package's own files: read per request, the ETag their hash."""
    try:
        with open(os.path.join(VIEW_STATIC, name), "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        return None
    return data, f'"{hashlib.sha1(data).hexdigest()}"'


async def view_script(request: web.Request) -> web.StreamResponse:
    """A module of the package's static/view folder (fixed names only: never a path)."""
    name = request.match_info["name"]
    if not _VIEW_SCRIPT.fullmatch(name):
        raise fail(404, f"no view script {name}")
    cached = _read_view_script(name)
    if cached is None:
        raise fail(404, f"no view script {name}")
    data, etag = cached
    headers = {"ETag": etag, "Cache-Control": REVALIDATE, "Content-Security-Policy": _VIEW_CSP}
    if etag_matches(request, etag):
        return not_modified(etag, **headers)
    return web.Response(body=data, content_type="text/javascript", charset="utf-8", headers=headers)
