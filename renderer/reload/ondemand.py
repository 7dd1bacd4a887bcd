"""The original's on-demand reload (its F5): every file loaded so far, fetched again by name.

REFERENCE 11: ``<base URL>/<name>`` (default http://localhost:5500/), 500 ms per file, the
local copy where a fetch fails (refused, timeout, 404).  Works against ``cli.py serve`` (its
flat ``/<name>`` scheme) and any static server that hosts the shader folder.

::

    request(names) --thread: every file at once, 500 ms each--> {name: FetchedFile}
    frame loop: poll_ready() -> files | None  (never waits)
        --> apply(cache, files): each variant in use resolved from those bytes (memory over
            the disk) --> ProgramCache.apply_revision --> swap() at the frame boundary
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
from dataclasses import dataclass
from urllib.parse import quote

from shaderkit.errors import ShaderkitError
from shaderkit.preprocess import Preprocessor
from shaderkit.source import FileSystemLoader, MemoryLoader, SourceCache
from shaderkit.variants import VariantResolver

DEFAULT_BASE = "http://localhost:5500/"
DEFAULT_TIMEOUT_S = 0.5
LOG = logging.getLogger("shaderkit.renderer.reload")


@dataclass(frozen=True)
class FetchedFile:
    name: str                  # relative to the shader root, "/" separated
    data: bytes | None         # None: neither the server nor the local copy had it
    source: str                # "remote", "local" or "missing"
    error: str | None = None   # why the remote copy was not taken


class OnDemandReload:
    def __init__(self, root: str, base_url: str = DEFAULT_BASE, *, timeout: float = DEFAULT_TIMEOUT_S,
                 logger: logging.Logger = LOG):
        self.root = os.path.realpath(root)
        self.base = base_url if base_url.endswith("/") else base_url + "/"
        self.timeout = timeout
        self.log = logger
        self._ready: dict | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.generation = 0

    # -- fetching ----------------------------------------------------------------------------
    def fetch(self, names) -> dict[str, FetchedFile]:
        """Every name at once, ``timeout`` each; blocks (use ``request`` from a frame loop)."""
        return asyncio.run(self._fetch_all(sorted(set(names))))

    def request(self, names) -> bool:
        """Start fetching in a thread; False when a request is still running."""
        if self._thread is not None and self._thread.is_alive():
            return False
        names = sorted(set(names))

        def work():
            files = self.fetch(names)
            with self._lock:
                self._ready = files

        self._thread = threading.Thread(target=work, name="shaderkit-ondemand", daemon=True)
        self._thread.start()
        return True

    def poll_ready(self) -> dict[str, FetchedFile] | None:
        if self._ready is None:
            return None
        with self._lock:
            files, self._ready = self._ready, None
        return files

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    async def _fetch_all(self, names: list[str]) -> dict[str, FetchedFile]:
        import aiohttp

        async with aiohttp.ClientSession() as session:
            got = await asyncio.gather(*(self._one(session, n) for n in names))
        return dict(zip(names, got))

    async def _one(self, session, name: str) -> FetchedFile:
        import aiohttp

        error = None
        try:
            async with session.get(self.base + quote(name),
                                   timeout=aiohttp.ClientTimeout(total=self.timeout)) as resp:
                if resp.status == 200:
                    return FetchedFile(name, await resp.read(), "remote")
                error = f"HTTP {resp.status}"
        except TimeoutError:
            error = f"no answer within {self.timeout * 1000:.0f} ms"
        except (aiohttp.ClientError, OSError) as err:
            error = type(err).__name__
        try:
            with open(os.path.join(self.root, name), "rb") as fh:
                return FetchedFile(name, fh.read(), "local", error)
        except OSError:
            return FetchedFile(name, None, "missing", error)

    # -- applying ----------------------------------------------------------------------------
    def loaded_names(self, cache) -> list[str]:
        """Every file the cache's programs read, relative to the root (what F5 re-downloads)."""
        names = set()
        for handle in cache.handles.values():
            for unit in handle.units.values():
                for path in unit.files:
                    real = os.path.realpath(path)
                    if real.startswith(self.root + os.sep):
                        names.add(os.path.relpath(real, self.root).replace(os.sep, "/"))
        return sorted(names)

    def apply(self, cache, files: dict[str, FetchedFile]) -> dict:
        """Stage every variant in use, resolved from ``files`` (the disk for the rest); the
        cache swaps at its next frame boundary. Returns {key: error} for those that failed."""
        self.generation += 1
        loader = _Overlay({os.path.join(self.root, *f.name.split("/")): f.data
                           for f in files.values() if f.data is not None})
        resolver = VariantResolver(cache.manifest, Preprocessor([self.root], cache=SourceCache(loader)))
        builds, failed = [], {}
        for key in list(cache.handles):
            try:
                builds.append(resolver.resolve(key, cache.target))
            except ShaderkitError as err:
                failed[key] = str(err)
                self.log.error("on-demand reload: %s: keeping the last good program\n%s", key, err)
        cache.apply_revision(builds, revision=f"on-demand {self.generation}")
        fell_back = sorted(f.name for f in files.values() if f.source != "remote")
        if fell_back:
            self.log.warning("on-demand reload: local copies used for %s", ", ".join(fell_back))
        return failed


class _Overlay(FileSystemLoader):
    """Fetched bytes first, the disk for anything else (a file the edit started to include)."""

    def __init__(self, files: dict[str, bytes]):
        self.memory = MemoryLoader({os.path.realpath(k): v for k, v in files.items()})

    def stat_key(self, path: str):
        key = self.memory.stat_key(path)
        return key if isinstance(key, tuple) else super().stat_key(path)

    def read(self, path: str) -> bytes:
        if isinstance(self.memory.stat_key(path), tuple):
            return self.memory.read(path)
        return super().read(path)
