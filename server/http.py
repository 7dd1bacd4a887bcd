"""HTTP plumbing shared by the handlers: JSON errors, conditional GETs, CORS, safe paths."""

from __future__ import annotations

import ipaddress
import json
import re

from aiohttp import web

from . import keys

JSON = "application/json"
# Where the web build (another origin) may read from, and what it may send/see.
CORS_METHODS = {"GET", "HEAD", "POST"}
CORS_REQUEST_HEADERS = "Content-Type, If-None-Match, Last-Event-ID, Cache-Control"
CORS_EXPOSE = "ETag, X-Shaderkit-Revision, X-Shaderkit-Epoch, Retry-After"

_ERRORS = {400: web.HTTPBadRequest, 403: web.HTTPForbidden, 404: web.HTTPNotFound,
           408: web.HTTPRequestTimeout, 409: web.HTTPConflict, 410: web.HTTPGone,
           421: web.HTTPMisdirectedRequest, 503: web.HTTPServiceUnavailable}
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def fail(status: int, reason: str, **headers) -> web.HTTPException:
    """An HTTP error with a JSON body that says why (raise the result)."""
    kwargs = {"text": json.dumps({"error": reason, "status": status}) + "\n",
              "content_type": JSON, "headers": headers or None}
    if status == 405:
        return web.HTTPMethodNotAllowed("OPTIONS", ("GET", "HEAD"), **kwargs)
    if status == 413:
        return web.HTTPRequestEntityTooLarge(0, 0, **kwargs)
    return _ERRORS[status](**kwargs)


def json_response(obj, status: int = 200, headers=None) -> web.Response:
    return web.Response(text=json.dumps(obj, sort_keys=True, indent=1) + "\n", status=status,
                        content_type=JSON, headers=headers)


def etag_matches(request: web.Request, etag: str) -> bool:
    """``If-None-Match`` (weak comparison, lists, ``*``) against one strong ETag."""
    header = request.headers.get("If-None-Match")
    if not header:
        return False
    bare = etag.strip('"')
    for tag in header.split(","):
        tag = tag.strip()
        if tag == "*" or tag.removeprefix("W/").strip('"') == bare:
            return True
    return False


def not_modified(etag: str, **headers) -> web.Response:
    return web.Response(status=304, headers={"ETag": etag, **headers})


# -- paths --------------------------------------------------------------------------------------
_BAD_PATH = re.compile(r"[\x00-\x1f\\%]")   # NUL and controls, backslash, leftover escapes


def checked_rel_path(raw: str) -> str:
    """A request path that may name a file of the snapshot; anything odd is refused (403).

    The snapshot dict is the only thing looked up, so nothing outside the root can be
    served whatever passes here; this only makes hostile shapes fail loudly.
    """
    if not raw or raw.startswith("/") or _BAD_PATH.search(raw) or re.match(r"[A-Za-z]:", raw):
        raise fail(403, "path not allowed")
    parts = raw.split("/")
    if any(p in ("", ".", "..") for p in parts):
        raise fail(403, "path not allowed")
    if any(p.startswith(".") for p in parts):
        raise fail(404, "no such file")
    return raw


# -- CORS and headers ---------------------------------------------------------------------------
def origin_allowed(origin: str, allowed: tuple[str, ...]) -> bool:
    """``*``, an exact origin, or ``scheme://host:*`` (any port, or none)."""
    if not origin:
        return False
    for pattern in allowed:
        if pattern == "*" or pattern == origin:
            return True
        if pattern.endswith(":*"):
            base = pattern[:-2]
            head, _, port = origin.rpartition(":")
            if origin == base or (head == base and port.isdigit()):
                return True
    return False


def host_name(header: str) -> str:
    """The name of a ``Host`` header: ``[::1]:80`` -> ``::1``, ``LocalHost.:80`` -> ``localhost``."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[1:header.find("]")] if "]" in header else header
    name, sep, port = header.rpartition(":")
    if sep and port.isdigit() and ":" not in name:
        header = name
    return header.rstrip(".")


def loopback_host(name: str, extra: tuple[str, ...] = ()) -> bool:
    """localhost, 127.x.y.z, ::1, or one of ``extra`` (``--allow-host``)."""
    if name == "localhost" or name in extra:
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


_host_verdicts: dict[tuple, bool] = {}     # (Host header, allowed hosts) -> served; bounded


def host_allowed(header: str | None, extra: tuple[str, ...]) -> bool:
    """DNS rebinding: a loopback-bound server serves loopback host names only (no Host: any)."""
    if not header:
        return True        # HTTP/1.0 without Host; a browser always sends one
    key = (header, extra)
    verdict = _host_verdicts.get(key)
    if verdict is None:
        verdict = loopback_host(host_name(header), tuple(h.lower().rstrip(".") for h in extra))
        if len(_host_verdicts) >= 512:
            _host_verdicts.clear()
        _host_verdicts[key] = verdict
    return verdict


@web.middleware
async def cors_preflight(request: web.Request, handler):
    """The Host check (DNS rebinding), the Origin check of writes (cross-site POSTs), and
    CORS preflights, which the router would call 405."""
    config = request.app[keys.config]
    headers = request.headers
    if config.loopback_only and not host_allowed(headers.get("Host"), config.allowed_hosts):
        raise fail(421, f"host {host_name(headers.get('Host', ''))!r} is not served here "
                        "(loopback names only; --allow-host adds names)")
    if request.method not in SAFE_METHODS:
        origin = headers.get("Origin")
        # Native clients send no Origin; a browser always does on a cross-site POST
        if origin is not None and not origin_allowed(origin, config.allowed_origins):
            raise fail(403, f"origin {origin or '(empty)'} may not post here (--allow-origin adds one)")
    if request.method == "OPTIONS" and "Access-Control-Request-Method" in headers:
        origin = request.headers.get("Origin", "")
        wanted = request.headers["Access-Control-Request-Method"].upper()
        if not origin_allowed(origin, config.allowed_origins):
            raise fail(403, f"origin {origin or '(none)'} is not allowed")
        if wanted not in CORS_METHODS or (wanted == "POST" and request.path != "/diagnostics"):
            raise fail(405, f"{wanted} is not allowed from another origin here")
        headers = {"Access-Control-Allow-Methods": "GET, HEAD, POST",
                   "Access-Control-Allow-Headers": CORS_REQUEST_HEADERS,
                   "Access-Control-Max-Age": "600"}
        if request.headers.get("Access-Control-Request-Private-Network") == "true":
            headers["Access-Control-Allow-Private-Network"] = "true"
        return web.Response(status=204, headers=headers)
    return await handler(request)


@web.middleware
async def json_errors(request: web.Request, handler):
    """aiohttp's own errors (404 of the router, 405, 413 of the body limit) as JSON too."""
    try:
        return await handler(request)
    except web.HTTPException as err:
        if err.status >= 400 and err.content_type != JSON:
            reason = err.reason if err.status != 413 else (
                f"request body over {request.app[keys.config].max_body_bytes} bytes")
            headers = {k: v for k, v in err.headers.items() if k in ("Allow", "Retry-After")}
            resp = json_response({"error": reason, "status": err.status}, err.status, headers)
            return resp
        raise


async def add_headers(request: web.Request, response: web.StreamResponse) -> None:
    """on_response_prepare: every response, streams and errors included."""
    h = response.headers
    h.setdefault("X-Content-Type-Options", "nosniff")
    h.setdefault("Referrer-Policy", "no-referrer")
    store = request.app[keys.store]
    h.setdefault("X-Shaderkit-Epoch", store.epoch)
    origin = request.headers.get("Origin")
    if origin and origin_allowed(origin, request.app[keys.config].allowed_origins):
        if request.method in ("GET", "HEAD", "OPTIONS") or request.path == "/diagnostics":
            h["Access-Control-Allow-Origin"] = origin
            h["Access-Control-Expose-Headers"] = CORS_EXPOSE
    h.add("Vary", "Origin")
