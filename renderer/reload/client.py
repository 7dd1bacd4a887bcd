"""The renderer's hot-reload client: complete revisions from a shaderkit server or a static bundle.

::

    client thread (its own asyncio loop, aiohttp, keep-alive connections):
        server  GET /changes?since=N&epoch=E (long-poll)  or  GET /manifest.json every 100 ms
        static  GET manifest.json every 100 ms, If-None-Match / If-Modified-Since (nginx, any)
        --> only the blobs and origin maps it does not hold, each checked against its hash
        --> a complete Revision in the ready slot (a newer one replaces one not yet taken)
        server gone: retried with backoff (50 ms doubling to 2 s); the last revision stays
    frame loop (GL thread): client.poll_ready() -> Revision | None, never waits
        --> HotReload.frame_boundary(): ProgramCache.reload + swap; a failure keeps the last
            good program, is logged once per distinct message and posted to /diagnostics
        --> or compile_revision(revision, ctx) + client.report(...) without a ProgramCache

The Revision document and its variant / unit lookups are ``reload.revision`` (importable
from here too).  The original's on-demand reload (fetch ``<base>/<name>`` per file, 500 ms
each, local copy as fallback) is ``reload.ondemand``; units, compiling and the ProgramCache
glue are ``reload.apply``.
"""

from __future__ import annotations

import asyncio
import email.utils
import hashlib
import logging
import threading
import time
from dataclasses import dataclass

from shaderkit import bundle
from shaderkit.bundle import BundleError, unit_from_blob

from .apply import CompiledVariant, HotReload, compile_revision
from .revision import Revision, RevisionError

__all__ = ["ReloadClient", "Revision", "HotReload", "compile_revision", "CompiledVariant",
           "unit_from_blob", "RevisionError"]

LOG = logging.getLogger("shaderkit.renderer.reload")
LONGPOLL_S = 20.0           # the server answers 304 after this; we then ask again
RECENT_S = 2.0              # a file this fresh may change again within its mtime second


@dataclass
class ClientStats:
    manifests: int = 0          # manifest bodies received (200)
    not_modified: int = 0       # 304 answers (polls and long-polls without news)
    blobs: int = 0              # blob texts fetched
    origins: int = 0
    revisions: int = 0          # complete revisions put in the ready slot
    dropped: int = 0            # ready revisions replaced before the frame loop took them
    failures: int = 0           # failed requests (connection refused, timeouts, bad answers)
    reports: int = 0            # diagnostics posted


class ReloadClient:
    """Follows a server (``http://host:5500``) or a static bundle base URL in a background thread.

    ``mode``: ``"longpoll"`` (server: /changes; a static base falls back to polling),
    ``"poll"`` (manifest.json every ``interval`` seconds with its validators) or ``"auto"``
    (long-poll where the server offers it).  ``targets``: fetch only these targets' texts.
    """

    def __init__(self, base_url: str, *, mode: str = "auto", interval: float = 0.1,
                 targets: tuple[str, ...] | None = None, origins: bool = True,
                 name: str | None = None, timeout: float = 5.0, backoff: tuple[float, float] = (0.05, 2.0),
                 longpoll_s: float = LONGPOLL_S, logger: logging.Logger = LOG):
        if mode not in ("auto", "longpoll", "poll"):
            raise ValueError(f"mode must be auto, longpoll or poll, not {mode!r}")
        self.base = base_url.rstrip("/")
        self.mode, self.interval, self.targets, self.want_origins = mode, interval, targets, origins
        self.name, self.timeout, self.backoff, self.longpoll_s = name, timeout, backoff, longpoll_s
        self.log = logger
        self.stats = ClientStats()
        self.static: bool | None = None           # known after the first manifest
        self.connected = False
        self.last_error: str | None = None
        self.current: Revision | None = None      # newest complete revision (client thread)
        self._ready: Revision | None = None
        self._lock = threading.Lock()
        self._texts: dict[str, str] = {}          # content-addressed: valid across revisions
        self._origins: dict[str, dict] = {}
        self._seen: dict[str, int] = {}           # message -> times (logged in full once)
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._started = threading.Event()
        self._outbox: asyncio.Queue | None = None
        self._revision_event = threading.Event()

    # -- life ------------------------------------------------------------------------------
    def start(self) -> "ReloadClient":
        if self._thread is None:
            self._thread = threading.Thread(target=self._thread_main, name="shaderkit-reload", daemon=True)
            self._thread.start()
            self._started.wait(5)
        return self

    def stop(self, flush_s: float = 1.0) -> None:
        """Stop the thread (queued reports get ``flush_s`` to go out); idempotent."""
        thread, loop = self._thread, self._loop
        if thread is None:
            return
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._begin_stop, flush_s)
            except RuntimeError:
                pass                              # the loop finished on its own
        thread.join(flush_s + 5)
        self._thread = None

    def __enter__(self) -> "ReloadClient":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the frame loop's side -------------------------------------------------------------
    def poll_ready(self) -> Revision | None:
        """The newest complete revision not handed out yet, or None; never waits."""
        if self._ready is None:               # the common case: no lock taken
            return None
        with self._lock:
            rev, self._ready = self._ready, None
        return rev

    def wait_ready(self, timeout: float) -> Revision | None:
        """Blocking variant for tools and tests (never call it from a frame loop)."""
        deadline = time.monotonic() + timeout
        while True:
            rev = self.poll_ready()
            if rev is not None or time.monotonic() >= deadline:
                return rev
            self._revision_event.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            self._revision_event.clear()

    def report(self, revision: Revision, results, *, vendor: str | None = None,
               renderer: str | None = None, ctx=None, log: bool = True) -> None:
        """Log failed results once per distinct message (``log``) and post every result to
        /diagnostics (server mode; a static base has none). Never waits for the network."""
        if ctx is not None:
            vendor = vendor or ctx.info.get("GL_VENDOR")
            renderer = renderer or ctx.info.get("GL_RENDERER")
        for r in results:
            if log and not r.ok:
                self.log_once(f"{r.program}[{r.variant}]@{r.target}: keeping the last good program\n"
                              f"{r.mapped_text()}")
            if self.static or revision.epoch == "static":
                continue
            body = {"revision": revision.number, "program": r.program, "variant": r.variant,
                    "target": r.target, "log": r.log, "vendor": vendor, "renderer": renderer}
            if self.name:
                body["client"] = self.name
            self._post(body)

    def log_once(self, message: str) -> None:
        seen = self._seen.get(message, 0)
        self._seen[message] = seen + 1
        if seen == 0:
            if len(self._seen) > 1024:            # bounded: forget the oldest messages
                self._seen.pop(next(iter(self._seen)))
            self.log.error("%s", message.rstrip())

    def _post(self, body: dict) -> None:
        loop, box = self._loop, self._outbox
        if loop is None or box is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(box.put_nowait, body)
        except RuntimeError:
            pass

    # -- the client thread -----------------------------------------------------------------
    def _thread_main(self) -> None:
        loop = asyncio.new_event_loop()
        try:
            loop.run_until_complete(self._main(loop))
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    def _begin_stop(self, flush_s: float) -> None:
        self._flush_s = flush_s
        self._stopping.set()

    async def _main(self, loop) -> None:
        import aiohttp

        self._loop, self._stopping, self._outbox = loop, asyncio.Event(), asyncio.Queue(maxsize=256)
        self._flush_s = 1.0
        self._started.set()
        connector = aiohttp.TCPConnector(limit=16, enable_cleanup_closed=False)
        async with aiohttp.ClientSession(connector=connector) as session:
            follow = asyncio.ensure_future(self._follow(session))
            sender = asyncio.ensure_future(self._send_reports(session))
            await self._stopping.wait()
            follow.cancel()
            await asyncio.gather(follow, return_exceptions=True)
            try:                                  # reports queued before stop still go out
                await asyncio.wait_for(self._outbox.join(), self._flush_s)
            except TimeoutError:
                pass
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)

    async def _follow(self, session) -> None:
        delay = self.backoff[0]
        validators: dict = {}     # of the newest manifest made into a complete revision
        while True:
            try:
                doc, received, fresh = await self._next_manifest(session, validators)
                if doc is not None:
                    await self._complete(session, doc, received)
                validators.update(fresh)          # only now: a failed fetch is asked for again
                if not self.connected:
                    self.log.info("reload: connected to %s", self.base)
                self.connected, self.last_error, delay = True, None, self.backoff[0]
            except asyncio.CancelledError:
                raise
            except Exception as err:  # noqa: BLE001 -- the client outlives any bad answer
                self.stats.failures += 1
                what = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
                if self.connected or self.last_error is None:
                    self.log.warning("reload: %s unreachable (%s); retrying with backoff", self.base, what)
                self.connected, self.last_error = False, what
                validators.pop("etag", None)      # a restarted server may reuse ETags
                validators.pop("last_modified", None)
                await asyncio.sleep(delay)
                delay = min(delay * 2, self.backoff[1])

    async def _next_manifest(self, session, validators: dict):
        """(manifest dict or None when unchanged, monotonic arrival time, new validators)."""
        import aiohttp

        cur = self.current
        if self.static is False and self.mode in ("auto", "longpoll") and cur is not None:
            params = {"since": str(cur.number), "timeout": str(self.longpoll_s)}
            if cur.epoch:
                params["epoch"] = cur.epoch
            if self.name:
                params["client"] = self.name
            timeout = aiohttp.ClientTimeout(total=self.longpoll_s + self.timeout)
            async with session.get(self.base + "/changes", params=params, timeout=timeout) as resp:
                if resp.status == 304:
                    self.stats.not_modified += 1
                    return None, time.monotonic(), {}
                body = await self._body(resp)
                return self._parse(body, resp), time.monotonic(), {}
        if cur is not None:
            await asyncio.sleep(self.interval)
        headers = {}
        if validators.get("etag") and not validators.get("recent"):
            headers["If-None-Match"] = validators["etag"]
        elif validators.get("last_modified") and not validators.get("recent"):
            headers["If-Modified-Since"] = validators["last_modified"]
        async with session.get(self.base + "/manifest.json", headers=headers,
                               timeout=aiohttp.ClientTimeout(total=self.timeout)) as resp:
            if resp.status == 304:
                self.stats.not_modified += 1
                return None, time.monotonic(), {}
            body = await self._body(resp)
            fresh = {"etag": resp.headers.get("ETag"), "last_modified": resp.headers.get("Last-Modified"),
                     "recent": _recently_modified(resp.headers), "digest": hashlib.sha256(body).hexdigest()}
            if fresh["digest"] == validators.get("digest"):
                return None, time.monotonic(), fresh   # an unconditional re-read: no change
            doc = self._parse(body, resp)
            if cur is not None and not self.static and doc.get("revision") == cur.number \
                    and doc.get("epoch") == cur.epoch:
                self._note_errors(doc)
                return None, time.monotonic(), fresh   # the same revision, only its errors changed
            return doc, time.monotonic(), fresh

    async def _body(self, resp) -> bytes:
        if resp.status != 200:
            raise RevisionError(f"GET {resp.url.path} answered {resp.status}")
        return await resp.read()

    def _parse(self, body: bytes, resp) -> dict:
        try:
            doc = bundle.read_manifest(body, resp.url.path)
        except BundleError as err:
            raise RevisionError(str(err)) from None
        self.stats.manifests += 1
        if self.static is None:
            self.static = "X-Shaderkit-Epoch" not in resp.headers and "epoch" not in doc
        return doc

    def _note_errors(self, doc: dict) -> None:
        for e in doc.get("errors") or ():
            self.log_once(f"server build failed (still serving revision {doc.get('revision')}): "
                          f"{e.get('location') or ''}: {e.get('message')}")

    async def _complete(self, session, doc: dict, received: float) -> None:
        """Fetch what the manifest names and is not held; publish the complete revision."""
        hashes = bundle.text_hashes(doc, self.targets)
        missing = sorted(h for h in hashes if h not in self._texts)
        lost = sorted(h for h in hashes if self.want_origins and h not in self._origins)
        sem = asyncio.Semaphore(8)
        await asyncio.gather(*(self._fetch(session, sem, h, "blob") for h in missing),
                             *(self._fetch(session, sem, h, "origin") for h in lost))
        for h in lost:   # fetched apart from its text: check they belong together
            try:
                bundle.read_origin(self._origins[h], f"origin map {h[:12]}", self._texts[h])
            except BundleError as err:
                del self._origins[h]
                raise RevisionError(str(err)) from None
        self._note_errors(doc)
        if self.static:
            number, epoch = (self.current.number + 1 if self.current else 1), "static"
        else:
            number, epoch = int(doc["revision"]), doc.get("epoch")
        rev = Revision(number, epoch, doc, {h: self._texts[h] for h in hashes},
                       {h: self._origins[h] for h in hashes if h in self._origins},
                       received, time.monotonic())
        self.current = rev
        self._texts = dict(rev.texts)             # keep what the newest revision uses
        self._origins = dict(rev.origins)
        with self._lock:
            if self._ready is not None:
                self.stats.dropped += 1
            self._ready = rev
        self.stats.revisions += 1
        self._revision_event.set()

    async def _fetch(self, session, sem, digest: str, kind: str) -> None:
        import aiohttp

        if self.static:
            path = "/" + (bundle.blob_path(digest) if kind == "blob" else bundle.origin_path(digest))
        else:
            path = f"/{kind}/{digest}"
        async with sem, session.get(self.base + path, timeout=aiohttp.ClientTimeout(total=self.timeout)) as resp:
            if resp.status != 200:
                raise RevisionError(f"GET {path} answered {resp.status}")
            data = await resp.read()
        try:
            if kind == "blob":
                self._texts[digest] = bundle.read_blob(digest, data)
                self.stats.blobs += 1
            else:
                self._origins[digest] = bundle.read_origin(data, f"origin map {digest[:12]}")
                self.stats.origins += 1
        except BundleError as err:
            raise RevisionError(str(err)) from None

    async def _send_reports(self, session) -> None:
        import aiohttp

        while True:
            body = await self._outbox.get()
            try:
                async with session.post(self.base + "/diagnostics", json=body,
                                        timeout=aiohttp.ClientTimeout(total=self.timeout)) as resp:
                    await resp.read()
                    if resp.status == 200:
                        self.stats.reports += 1
                    else:
                        self.log_once(f"reload: POST /diagnostics answered {resp.status}")
            except (aiohttp.ClientError, TimeoutError, OSError) as err:
                self.log_once(f"reload: could not post diagnostics: {type(err).__name__}")
            finally:
                self._outbox.task_done()


def _recently_modified(headers) -> bool:
    """True when Last-Modified is within RECENT_S of Date: a static server's ETag (mtime in
    seconds and size, as nginx makes it) may then stay equal across a same-size rewrite."""
    try:
        modified = email.utils.parsedate_to_datetime(headers["Last-Modified"]).timestamp()
        now = email.utils.parsedate_to_datetime(headers["Date"]).timestamp() if "Date" in headers \
            else time.time()
    except (KeyError, TypeError, ValueError):
        return False
    return now - modified < RECENT_S
