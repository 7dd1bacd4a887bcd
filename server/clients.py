"""Who is connected (long-polls, event streams) and a hard cap on how many may wait at once.

A slot is held by a handler while it waits; the handler watches its connection (see
``routes._gone``) and leaves within ``GONE_CHECK_S`` of the client closing it, and
``summary()`` / ``acquire()`` drop any slot whose transport is already closed, so a client
that went away never keeps a slot nor shows as connected.
"""

from __future__ import annotations

import itertools
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

GONE_CHECK_S = 0.25        # how often a waiting handler looks whether its client is still there


class TooManyWaiters(Exception):
    """Every waiting slot is taken; the handler answers 503 with Retry-After."""


@dataclass
class Connection:
    ident: int
    kind: str                 # "events" or "changes"
    client: str               # the client's own name (?client=) or its address
    remote: str
    user_agent: str
    since: float = field(default_factory=time.time)
    alive: Callable[[], bool] = field(default=lambda: True, repr=False, compare=False)


class ConnectionRegistry:
    """Bounded: beyond ``limit`` open waiters a new one is refused instead of queued."""

    def __init__(self, limit: int):
        self.limit = limit
        self.open: dict[int, Connection] = {}
        self.seen: dict[str, float] = {}          # client -> last time it connected
        self._ids = itertools.count(1)
        self.max_seen = 256

    def acquire(self, kind: str, client: str, remote: str, user_agent: str,
                alive: Callable[[], bool] | None = None) -> Connection:
        if len(self.open) >= self.limit:
            self.prune()
        if len(self.open) >= self.limit:
            raise TooManyWaiters(f"{len(self.open)} clients are waiting already (limit {self.limit})")
        conn = Connection(next(self._ids), kind, client, remote, user_agent[:200])
        if alive is not None:
            conn.alive = alive
        self.open[conn.ident] = conn
        self.touch(client)
        return conn

    def release(self, conn: Connection) -> None:
        self.open.pop(conn.ident, None)
        self.touch(conn.client)

    def prune(self) -> None:
        """Forget slots whose connection is closed (their handler leaves soon after)."""
        for conn in [c for c in self.open.values() if not c.alive()]:
            self.release(conn)

    @contextmanager
    def waiting(self, kind: str, client: str, remote: str, user_agent: str,
                alive: Callable[[], bool] | None = None):
        conn = self.acquire(kind, client, remote, user_agent, alive)
        try:
            yield conn
        finally:
            self.release(conn)

    def touch(self, client: str) -> None:
        self.seen.pop(client, None)
        self.seen[client] = time.time()
        while len(self.seen) > self.max_seen:
            self.seen.pop(next(iter(self.seen)))

    def summary(self) -> list[dict]:
        self.prune()
        by_client: dict[str, dict] = {}
        for conn in self.open.values():
            entry = by_client.setdefault(conn.client, {
                "client": conn.client, "remote": conn.remote, "user_agent": conn.user_agent,
                "connections": {}, "since": conn.since})
            entry["connections"][conn.kind] = entry["connections"].get(conn.kind, 0) + 1
            entry["since"] = min(entry["since"], conn.since)
        return sorted(by_client.values(), key=lambda e: e["client"])
