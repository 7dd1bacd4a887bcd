"""Every route of the server, registered in ``setup_routes``; handlers only read the store."""

from __future__ import annotations

import asyncio
import json
import logging
import re

from aiohttp import web

from . import keys
from .build import rel_path
from .clients import GONE_CHECK_S, TooManyWaiters
from .http import JSON, checked_rel_path, etag_matches, fail, json_response, not_modified
from .pages import live_page, status_page, view_page, view_script
from .reports import BadReport, map_for_revision, report_revision, stored_report
from .revisions import Revision
from .tiles import HEIGHTS, ORTHO, TileNotFound, TilesBusy, TileSourceFailed

_HASH = re.compile(r"[0-9a-f]{64}")
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "no-cache"
TEXT = "text/plain"
INLINE_BODY = 16 * 1024       # reports larger than this are mapped on the report thread
MAX_PENDING_REPORTS = 8       # reports waiting for the report thread; beyond: 503
log = logging.getLogger("shaderkit.server")


def setup_routes(app: web.Application) -> None:
    r = app.router
    r.add_get("/", status_page, name="status")
    r.add_get("/live", live_page, name="live")               # before /{path}: WebGL2 client page
    r.add_get("/view", view_page, name="view")               # before /{path}: the WebGL2 renderer
    r.add_get("/view/{name}", view_script, name="view_script")
    r.add_get("/manifest.json", manifest, name="manifest")
    r.add_get("/blob/{digest}", blob, name="blob")
    r.add_get("/origin/{digest}", origin, name="origin")
    r.add_get("/changes", changes, name="changes", allow_head=False)
    r.add_get("/events", events, name="events", allow_head=False)
    for path in ("/changes", "/events"):      # else HEAD would fall through to the file route
        r.add_route("HEAD", path, _get_only)
    r.add_get("/diagnostics", get_diagnostics, name="diagnostics")
    r.add_post("/diagnostics", post_diagnostics)
    if keys.tiles in app:       # serve --dem / --tiles: before the flat file route
        r.add_get("/tiles/{path:.*}", height_tile, name="height_tile")
        r.add_get("/ortho/{path:.*}", ortho_tile, name="ortho_tile")
    r.add_get("/shaders/{path:.*}", source_file, name="shader_file")
    r.add_get("/{path:.+}", source_file, name="flat_file")   # the original's http://host:5500/x.frag


async def _get_only(request: web.Request) -> web.StreamResponse:
    raise web.HTTPMethodNotAllowed(request.method, ["GET"])


def _alive(request: web.Request):
    """A check that the client of ``request`` is still connected (its transport open)."""
    def alive() -> bool:
        transport = request.transport
        return transport is not None and not transport.is_closing()
    return alive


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
    body = _BLOB_BYTES.get(digest)
    if body is None:          # encoded once: blobs are immutable
        if len(_BLOB_BYTES) >= 4096:
            _BLOB_BYTES.clear()
        body = _BLOB_BYTES[digest] = unit.text.encode("utf-8")
    return web.Response(body=body, content_type=TEXT, charset="utf-8", headers=headers)


_BLOB_BYTES: dict[str, bytes] = {}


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


# -- terrain tiles (tiles.py) -------------------------------------------------------------------
async def height_tile(request: web.Request) -> web.StreamResponse:
    if request.match_info["path"] == "metadata.json":
        return json_response(request.app[keys.tiles].describe(), headers={"Cache-Control": "no-store"})
    return await _tile(request, HEIGHTS)


async def ortho_tile(request: web.Request) -> web.StreamResponse:
    return await _tile(request, ORTHO)


async def _tile(request: web.Request, layer: str) -> web.StreamResponse:
    """A tile's exact bytes, immutable, by its content hash; 404 for anything not a tile here."""
    try:
        tile = await request.app[keys.tiles].get(layer, request.match_info["path"])
    except TileNotFound as err:
        if layer == ORTHO and request.query.get("absent") == "204" and _is_grid_tile(request):
            # no photo for a tile of the grid: 204 on request (/view), so a browser logs no
            # "failed to load resource" error for every tile without a photo
            return web.Response(status=204, headers={"Cache-Control": "no-cache"})
        raise fail(404, str(err)) from None
    except TilesBusy as err:
        raise fail(503, str(err), **{"Retry-After": "1"}) from None
    except TileSourceFailed as err:
        log.warning("%s", err)
        raise web.HTTPInternalServerError(text=json.dumps({"error": str(err), "status": 500}) + "\n",
                                          content_type=JSON) from None
    headers = {"ETag": tile.etag, "Cache-Control": IMMUTABLE}
    if etag_matches(request, tile.etag):
        return not_modified(tile.etag, **headers)
    return web.Response(body=tile.body, content_type=tile.content_type, headers=headers)


def _is_grid_tile(request: web.Request) -> bool:
    tiles = request.app[keys.tiles]
    try:
        tiles.parse(ORTHO, request.match_info["path"])
    except TileNotFound:
        return False
    return tiles.has_ortho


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
        alive = _alive(request)
        try:
            with app[keys.connections].waiting("changes", _client_name(request), request.remote or "",
                                              request.headers.get("User-Agent", ""), alive):
                loop = asyncio.get_running_loop()
                deadline = loop.time() + timeout
                # in slices: a client that went away frees its slot within GONE_CHECK_S
                while rev is None and not store.closing and alive():
                    remaining = deadline - loop.time()
                    if remaining <= 0:
                        break
                    rev = await store.wait_revision(since, epoch, min(remaining, GONE_CHECK_S))
        except TooManyWaiters as err:
            raise fail(503, str(err), **{"Retry-After": "5"}) from None
        if rev is None and not alive():
            return web.Response(status=204)     # nobody reads it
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
    alive = _alive(request)
    try:
        conn = registry.acquire("events", _client_name(request), request.remote or "",
                                request.headers.get("User-Agent", ""), alive)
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
            loop = asyncio.get_running_loop()
            ping_at = loop.time() + config.sse_ping_s
            changed = False
            while not changed and alive():      # in slices: a closed client leaves at once
                remaining = ping_at - loop.time()
                if remaining <= 0:
                    break
                changed = await store.wait_change(version, min(remaining, GONE_CHECK_S))
            if not alive():
                break
            if not changed:
                await send(b": ping\n\n")
    except (ConnectionError, TimeoutError):
        pass   # the client is gone, or too slow to keep
    finally:
        registry.release(conn)
    return resp


# -- diagnostics --------------------------------------------------------------------------------
async def post_diagnostics(request: web.Request) -> web.StreamResponse:
    """Origin and Host were checked by the guard middleware (http.cors_preflight)."""
    app = request.app
    config = app[keys.config]
    if request.content_length is not None and request.content_length > config.max_body_bytes:
        raise fail(413, f"request body over {config.max_body_bytes} bytes")
    try:           # client_max_size enforces the limit without a length; a slow body is cut
        raw = await asyncio.wait_for(request.read(), config.body_timeout_s)
    except TimeoutError:
        raise fail(408, f"request body not received within {config.body_timeout_s:g} s") from None
    jobs = app[keys.report_jobs]
    big = len(raw) > INLINE_BODY
    if big and jobs["n"] >= MAX_PENDING_REPORTS:
        raise fail(503, f"{jobs['n']} reports are being mapped already", **{"Retry-After": "1"})
    try:
        body = await _off_loop(jobs, json.loads, raw) if big else json.loads(raw)
    except UnicodeDecodeError:
        raise fail(400, "malformed JSON: not UTF-8") from None
    except ValueError as err:
        raise fail(400, f"malformed JSON: {err}") from None
    except RecursionError:
        raise fail(400, "malformed JSON: nested too deeply") from None
    board = app[keys.diagnostics]
    try:
        rev = report_revision(body, app[keys.store])
        fallback = request.remote or "unknown"
        if len(raw) <= INLINE_BODY:
            report = map_for_revision(body, rev, fallback)
            stored = stored_report(report, board.max_client_bytes)
        else:     # big logs: parse, map and encode off the event loop, one at a time
            report, stored = await _off_loop(jobs, _map_and_store, body, rev, fallback,
                                             board.max_client_bytes)
    except BadReport as err:
        raise fail(err.status, err.reason) from None
    board.record(report, stored)
    app[keys.store].poke()
    return web.Response(body=stored.json + b"\n", content_type=JSON)


async def _off_loop(jobs: dict, fn, *args):
    """Run ``fn`` on the one report thread (counted against MAX_PENDING_REPORTS)."""
    jobs["n"] += 1
    try:
        return await asyncio.get_running_loop().run_in_executor(jobs["executor"], fn, *args)
    finally:
        jobs["n"] -= 1


def _map_and_store(body, rev, fallback, max_bytes):
    report = map_for_revision(body, rev, fallback)
    return report, stored_report(report, max_bytes)


async def get_diagnostics(request: web.Request) -> web.StreamResponse:
    """Paged: whole clients, newest first, up to ``max_page_bytes``; ``?offset=`` from ``next``."""
    app = request.app
    store, config = app[keys.store], app[keys.config]
    raw = request.query.get("offset", "0")
    if not raw.isdigit():
        raise fail(400, "'offset' must be a number (the 'next' of the previous page)")
    client = request.query.get("client") or None
    body = app[keys.diagnostics].page(int(raw), config.max_page_bytes, client,
                                      head={"revision": store.current.number, "epoch": store.epoch})
    return web.Response(body=body, content_type=JSON, headers={"Cache-Control": "no-store"})
