"""Revisions: immutable, complete snapshots with increasing numbers, and waiting for the next.

A ``Revision`` holds the files it was built from, the bundle-shaped program table and the
units behind every blob hash, so every response about revision N (manifest, blobs, files,
origin maps, diagnostics mapping) comes from N alone.  The store is touched from the event
loop only; builds run elsewhere and hand over finished results.

``epoch`` changes with every server start: a client that knows revision N of another epoch
is answered at once instead of waiting for N + 1 of this one.
"""

from __future__ import annotations

import asyncio
import hashlib
import secrets
import time
from datetime import datetime, timezone
from collections import OrderedDict
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from shaderkit.bundle import MATRIX_FORMAT, manifest_bytes, manifest_document
from shaderkit.unit import Unit

from .build import BuildResult
from .snapshot import Snapshot


@dataclass(frozen=True)
class Revision:
    number: int
    snapshot: Snapshot
    programs: Mapping            # bundle shape: name -> {stages, axes, variants}
    targets: tuple[str, ...]
    blobs: Mapping[str, Unit]    # canonical hash -> the unit whose text is served
    has_manifest: bool = True
    created: float = field(default_factory=time.time)
    residuals: Mapping | None = None   # a matrix revision (--variants all): its residuals' define lines

    @property
    def is_matrix(self) -> bool:
        return self.residuals is not None

    def document(self, epoch: str, errors: list) -> dict:
        extra = dict(revision=self.number, epoch=epoch, published=self.published,
                     files=dict(self.snapshot.digests), errors=errors)
        if self.is_matrix:
            return {"format": MATRIX_FORMAT, "targets": list(self.targets), "programs": dict(self.programs),
                    "residuals": dict(self.residuals), **extra}
        return manifest_document(self.programs, self.targets, **extra)

    @property
    def published(self) -> str | None:
        """When the revision was published: ISO-8601 UTC (None for the empty revision 0)."""
        if not self.number:
            return None
        return datetime.fromtimestamp(self.created, timezone.utc).isoformat(timespec="milliseconds") \
            .replace("+00:00", "Z")


@dataclass
class BuildStatus:
    attempts: int = 0
    last_ok: bool = True
    last_seconds: float = 0.0
    last_time: float = 0.0
    failures_in_a_row: int = 0
    skipped: tuple[str, ...] = ()


class RevisionStore:
    def __init__(self, root: str, keep: int = 16):
        self.epoch = secrets.token_hex(6)
        self.keep = keep
        empty = Snapshot(root, MappingProxyType({}), MappingProxyType({}))
        self.current = Revision(0, empty, MappingProxyType({}), (), MappingProxyType({}), False)
        self.history: OrderedDict[int, Revision] = OrderedDict()
        self.errors: list[dict] = []         # of the newest build attempt (empty: it succeeded)
        self.status = BuildStatus()
        self.version = 0                     # bumps on every publish or change of errors
        self._changed = asyncio.Event()
        self._closing = False
        self._errors_version = 0
        self._doc_cache: tuple[tuple, bytes, str] | None = None

    # -- writing (event loop only) --------------------------------------------------------
    def publish(self, result: BuildResult) -> Revision | None:
        """Record a build; a successful one with new content becomes revision N + 1."""
        st = self.status
        st.attempts += 1
        st.last_seconds, st.last_time = result.seconds, time.time()
        st.skipped = result.snapshot.skipped
        if not result.ok:
            st.last_ok = False
            st.failures_in_a_row += 1
            if result.errors != self.errors:
                self.errors = result.errors
                self._errors_version += 1
                self._bump()
            return None
        st.last_ok, st.failures_in_a_row = True, 0
        had_errors = bool(self.errors)
        if had_errors:
            self.errors = []
            self._errors_version += 1
        if self.current.number and result.snapshot.same_content(self.current.snapshot):
            if had_errors:
                self._bump()          # back to what is served: the errors are gone
            return None
        # A hash keeps the text first published under it while it stays served: blobs are
        # immutable for clients that cache them forever (equal hashes compile alike).
        old = self.current.blobs
        blobs = {h: old.get(h, unit) for h, unit in result.blobs.items()}
        rev = Revision(self.current.number + 1, result.snapshot, _frozen(result.programs),
                       tuple(result.targets), MappingProxyType(blobs), result.has_manifest,
                       residuals=None if result.residuals is None else _frozen(result.residuals))
        self.current = rev
        self.history[rev.number] = rev
        while len(self.history) > self.keep:
            self.history.popitem(last=False)
        self._bump()
        return rev

    def poke(self) -> None:
        """Wake event streams for news that is not a revision (a client's report)."""
        self._bump()

    def close(self) -> None:
        """Wake every waiter for good (server shut-down)."""
        self._closing = True
        self._bump()

    def _bump(self) -> None:
        self.version += 1
        self._changed.set()
        self._changed = asyncio.Event()

    # -- reading ----------------------------------------------------------------------------
    @property
    def closing(self) -> bool:
        return self._closing

    def get(self, number: int) -> Revision | None:
        return self.history.get(number)

    def blob(self, digest: str) -> Unit | None:
        for rev in reversed(self.history.values()):
            unit = rev.blobs.get(digest)
            if unit is not None:
                return unit
        return None

    def manifest_body(self) -> tuple[bytes, str]:
        """(JSON bytes, strong ETag) of the current revision with the newest errors."""
        key = (self.current.number, self._errors_version)   # not ``version``: pokes change nothing
        if self._doc_cache is None or self._doc_cache[0] != key:
            doc = self.current.document(self.epoch, self.errors)
            body = manifest_bytes(doc)
            self._doc_cache = (key, body, '"' + hashlib.sha256(body).hexdigest()[:32] + '"')
        return self._doc_cache[1], self._doc_cache[2]

    async def wait_change(self, seen_version: int, timeout: float) -> bool:
        """Wait until ``version`` differs from ``seen_version``; False on timeout."""
        deadline = asyncio.get_running_loop().time() + timeout
        while self.version == seen_version and not self._closing:
            event = self._changed
            remaining = deadline - asyncio.get_running_loop().time()
            if remaining <= 0:
                return False
            try:
                await asyncio.wait_for(event.wait(), remaining)
            except TimeoutError:
                return False
        return True

    async def wait_revision(self, since: int, epoch: str | None, timeout: float) -> Revision | None:
        """The current revision once it is newer than ``since`` (of ``epoch``); None on timeout."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            cur = self.current
            stale = (epoch is not None and epoch != self.epoch) or since > cur.number
            if cur.number > 0 and (cur.number > since or stale):
                return cur
            if self._closing:
                return None
            remaining = deadline - loop.time()
            if remaining <= 0 or not await self.wait_change(self.version, remaining):
                return None


def _frozen(programs: dict) -> Mapping:
    # Shallow: handlers only read; the JSON document is built from it once per version.
    return MappingProxyType(programs)
