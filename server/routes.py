"""Every route of the server, registered in ``setup_routes``; handlers only read the store."""

from __future__ import annotations

import asyncio
import json
import re
import time

from aiohttp import web

from . import keys
from .build import rel_path, render_diagnostic
from .clients import TooManyWaiters
from .http import JSON, checked_rel_path, etag_matches, fail, json_response, not_modified
from .reports import BadReport, map_report
from .revisions import Revision

_HASH = re.compile(r"[0-9a-f]{64}")
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "no-cache"
TEXT = "text/plain"


def setup_routes(app: web.Application) -> None:
    r = app.router
    r.add_get("/", status_page, name="status")
    r.add_get("/live", live_page, name="live")               # before /{path}: WebGL2 client page
    r.add_get("/manifest.json", manifest, name="manifest")
    r.add_get("/blob/{digest}", blob, name="blob")
    r.add_get("/origin/{digest}", origin, name="origin")
    r.add_get("/changes", changes, name="changes", allow_head=False)
    r.add_get("/events", events, name="events", allow_head=False)
    r.add_get("/diagnostics", get_diagnostics, name="diagnostics")
    r.add_post("/diagnostics", post_diagnostics)
    r.add_get("/shaders/{path:.*}", source_file, name="shader_file")
    r.add_get("/{path:.+}", source_file, name="flat_file")   # the original's http://host:5500/x.frag


def _revision_headers(rev: Revision, **extra) -> dict:
    return {"X-Shaderkit-Revision": str(rev.number), **extra}


def _client_name(request: web.Request) -> str:
    name = request.query.get("client", "")
    if re.fullmatch(r"[\w.:@+\- ]{1,64}", name):
        return name
    return request.remote or "unknown"


# -- manifest, blobs, files ---------------------------------------------------------------------
async def manifest(request: web.Request) -> web.StreamResponse:
    store = request.app[keys.store]
    body, etag = store.manifest_body()
    headers = _revision_headers(store.current, ETag=etag, **{"Cache-Control": REVALIDATE})
    if etag_matches(request, etag):
        return not_modified(etag, **headers)
    return web.Response(body=body, content_type=JSON, headers=headers)


def _blob_unit(request: web.Request):
    digest = request.match_info["digest"]
    if not _HASH.fullmatch(digest):
        raise fail(404, "not a blob hash (64 hex digits)")
    unit = request.app[keys.store].blob(digest)
    if unit is None:
        raise fail(404, f"no blob {digest} in the revisions kept")
    return digest, unit


async def blob(request: web.Request) -> web.StreamResponse:
    digest, unit = _blob_unit(request)
    etag = f'"{digest}"'
    headers = {"ETag": etag, "Cache-Control": IMMUTABLE}
    if etag_matches(request, etag):
        return not_modified(etag, **headers)
    return web.Response(text=unit.text, content_type=TEXT, headers=headers)


async def origin(request: web.Request) -> web.StreamResponse:
    digest, unit = _blob_unit(request)
    etag = f'"o-{digest}"'
    headers = {"ETag": etag, "Cache-Control": IMMUTABLE}
    if etag_matches(request, etag):
        return not_modified(etag, **headers)
    root = request.app[keys.store].current.snapshot.root
    return json_response(unit.to_origin_json(lambda p: rel_path(p, root)), headers=headers)


def _revision_of(request: web.Request) -> Revision:
    store = request.app[keys.store]
    raw = request.query.get("rev")
    if raw is None:
        return store.current
    if not raw.isdigit():
        raise fail(400, "'rev' must be a revision number")
    rev = store.get(int(raw))
    if rev is None:
        number = int(raw)
        if 0 < number < store.current.number:
            raise fail(410, f"revision {number} is no longer kept (current {store.current.number})")
        raise fail(404, f"no revision {number} (current {store.current.number})")
    return rev


async def source_file(request: web.Request) -> web.StreamResponse:
    rel = checked_rel_path(request.match_info["path"])
    rev = _revision_of(request)
    data = rev.snapshot.files.get(rel)       # the snapshot is all there is: never the disk
    if data is None:
        raise fail(404, f"no file {rel} at revision {rev.number}")
    etag = f'"{rev.snapshot.digests[rel]}"'
    headers = _revision_headers(rev, ETag=etag, **{"Cache-Control": REVALIDATE})
    if etag_matches(request, etag):
        return not_modified(etag, **headers)
    return web.Response(body=data, content_type=TEXT, charset="utf-8", headers=headers)


# -- waiting for revisions ----------------------------------------------------------------------
def _float_arg(request: web.Request, name: str, default: float, upper: float) -> float:
    raw = request.query.get(name)
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        raise fail(400, f"'{name}' must be a number of seconds") from None
    if not value >= 0:    # NaN too
        raise fail(400, f"'{name}' must be >= 0")
    return min(value, upper)


async def changes(request: web.Request) -> web.StreamResponse:
    """Long-poll: the manifest as soon as a revision newer than ``since`` exists, else 304."""
    app = request.app
    config, store = app[keys.config], app[keys.store]
    raw = request.query.get("since", "0")
    if not raw.isdigit():
        raise fail(400, "'since' must be a revision number")
    since = int(raw)
    timeout = _float_arg(request, "timeout", config.default_longpoll_s, config.max_longpoll_s)
    epoch = request.query.get("epoch") or None
    rev = await store.wait_revision(since, epoch, 0)
    if rev is None and timeout > 0 and not store.closing:
        try:
            with app[keys.connections].waiting("changes", _client_name(request), request.remote or "",
                                              request.headers.get("User-Agent", "")):
                rev = await store.wait_revision(since, epoch, timeout)
        except TooManyWaiters as err:
            raise fail(503, str(err), **{"Retry-After": "5"}) from None
    if store.closing:
        raise fail(503, "server is shutting down", **{"Retry-After": "1"})
    if rev is None:
        return web.Response(status=304, headers=_revision_headers(store.current))
    body, etag = store.manifest_body()
    return web.Response(body=body, content_type=JSON,
                        headers=_revision_headers(store.current, ETag=etag,
                                                  **{"Cache-Control": "no-store"}))


def _sse(event: str, data: dict, ident: str | None = None) -> bytes:
    head = f"event: {event}\n" + (f"id: {ident}\n" if ident else "")
    return (head + "data: " + json.dumps(data, sort_keys=True) + "\n\n").encode()


async def events(request: web.Request) -> web.StreamResponse:
    """Server-Sent Events: ``revision`` (new snapshot), ``errors`` (build errors changed),
    ``diagnostics`` (a client reported); ``: ping`` comments keep idle streams alive."""
    app = request.app
    config, store, board = app[keys.config], app[keys.store], app[keys.diagnostics]
    registry = app[keys.connections]
    try:
        conn = registry.acquire("events", _client_name(request), request.remote or "",
                                request.headers.get("User-Agent", ""))
    except TooManyWaiters as err:
        raise fail(503, str(err), **{"Retry-After": "5"}) from None
    resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store",
                                       "X-Accel-Buffering": "no"})
    sent_rev = request.headers.get("Last-Event-ID", "")
    sent_errors, sent_board = None, board.version

    async def send(chunk: bytes) -> None:
        # A client that does not read is dropped rather than waited for
        await asyncio.wait_for(resp.write(chunk), config.write_timeout_s)

    try:
        await resp.prepare(request)
        await send(b"retry: 2000\n\n")
        while not store.closing:
            version, cur = store.version, store.current
            ident = f"{store.epoch}-{cur.number}"
            if cur.number and ident != sent_rev:
                await send(_sse("revision", {"revision": cur.number, "epoch": store.epoch,
                                             "programs": sorted(cur.programs)}, ident))
                sent_rev = ident
            if store.errors != sent_errors:
                if store.errors or sent_errors is not None:
                    await send(_sse("errors", {"revision": cur.number, "errors": store.errors}))
                sent_errors = store.errors
            if board.version != sent_board:
                sent_board = board.version
                await send(_sse("diagnostics", {"clients": len(board.clients)}))
            if not await store.wait_change(version, config.sse_ping_s):
                await send(b": ping\n\n")
    except (ConnectionError, TimeoutError):
        pass   # the client is gone, or too slow to keep
    finally:
        registry.release(conn)
    return resp


# -- diagnostics --------------------------------------------------------------------------------
async def post_diagnostics(request: web.Request) -> web.StreamResponse:
    config = request.app[keys.config]
    if request.content_length is not None and request.content_length > config.max_body_bytes:
        raise fail(413, f"request body over {config.max_body_bytes} bytes")
    raw = await request.read()          # client_max_size enforces the limit without a length
    try:
        body = json.loads(raw)
    except UnicodeDecodeError:
        raise fail(400, "malformed JSON: not UTF-8") from None
    except ValueError as err:
        raise fail(400, f"malformed JSON: {err}") from None
    try:
        report = map_report(body, request.app[keys.store], request.remote or "unknown")
    except BadReport as err:
        raise fail(err.status, err.reason) from None
    board = request.app[keys.diagnostics]
    board.record(report)
    request.app[keys.store].poke()
    return json_response(report)


async def get_diagnostics(request: web.Request) -> web.StreamResponse:
    store = request.app[keys.store]
    return json_response({"revision": store.current.number, "epoch": store.epoch,
                          **request.app[keys.diagnostics].as_json()},
                         headers={"Cache-Control": "no-store"})


# -- the status page ----------------------------------------------------------------------------
async def status_page(request: web.Request) -> web.StreamResponse:
    app = request.app
    store, reloader = app[keys.store], app[keys.reloader]
    cur = store.current
    programs = [{"name": name, "stages": entry["stages"], "axes": list(entry["axes"]),
                 "variants": len(entry["variants"]),
                 "targets": sorted({t for v in entry["variants"].values() for t in v})}
                for name, entry in sorted(cur.programs.items())]
    html = app[keys.templates].get_template("status.html.j2").render(
        revision=cur, epoch=store.epoch, programs=programs, root=cur.snapshot.root or app[keys.config].root,
        errors=[dict(d, rendered=render_diagnostic(d)) for d in store.errors],
        status=store.status, reloader=reloader, now=time.time(),
        connections=app[keys.connections].summary(),
        clients=app[keys.diagnostics].as_json()["clients"], render=render_diagnostic)
    return web.Response(text=html, content_type="text/html", headers={
        "Cache-Control": "no-store",
        "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "
                                   "script-src 'unsafe-inline'; connect-src 'self'"})


async def live_page(request: web.Request) -> web.StreamResponse:
    """The browser client: compiles every program in WebGL2, posts its logs, follows /events."""
    html = request.app[keys.templates].get_template("live.html.j2").render(epoch=request.app[keys.store].epoch)
    return web.Response(text=html, content_type="text/html", headers={
        "Cache-Control": "no-store",
        "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "
                                   "script-src 'unsafe-inline'; connect-src 'self'"})
