"""Who is connected (long-polls, event streams) and a hard cap on how many may wait at once."""

from __future__ import annotations

import itertools
import time
from contextlib import contextmanager
from dataclasses import dataclass, field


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


class ConnectionRegistry:
    """Bounded: beyond ``limit`` open waiters a new one is refused instead of queued."""

    def __init__(self, limit: int):
        self.limit = limit
        self.open: dict[int, Connection] = {}
        self.seen: dict[str, float] = {}          # client -> last time it connected
        self._ids = itertools.count(1)
        self.max_seen = 256

    def acquire(self, kind: str, client: str, remote: str, user_agent: str) -> Connection:
        if len(self.open) >= self.limit:
            raise TooManyWaiters(f"{len(self.open)} clients are waiting already (limit {self.limit})")
        conn = Connection(next(self._ids), kind, client, remote, user_agent[:200])
        self.open[conn.ident] = conn
        self.touch(client)
        return conn

    def release(self, conn: Connection) -> None:
        self.open.pop(conn.ident, None)
        self.touch(conn.client)

    @contextmanager
    def waiting(self, kind: str, client: str, remote: str, user_agent: str):
        conn = self.acquire(kind, client, remote, user_agent)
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
        by_client: dict[str, dict] = {}
        for conn in self.open.values():
            entry = by_client.setdefault(conn.client, {
                "client": conn.client, "remote": conn.remote, "user_agent": conn.user_agent,
                "connections": {}, "since": conn.since})
            entry["connections"][conn.kind] = entry["connections"].get(conn.kind, 0) + 1
            entry["since"] = min(entry["since"], conn.since)
        return sorted(by_client.values(), key=lambda e: e["client"])
