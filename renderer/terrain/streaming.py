"""Tiles streamed on worker threads: a frame asks for tiles and draws what has arrived.

``TileLoader(source)`` keeps a queue of fetch jobs and worker threads that run them, best rank
first.  A job is one fetch of one tile, of one of three kinds::

    request(tiles, coarse) -> COARSE stand-ins (ranked first) -> TILE fetches (nearest first)
        a TILE that arrived non-empty -> a NEIGHBOUR job for each of its four same-zoom edge
        neighbours (terrain/apron.py) not in memory, ranked just behind that tile
    a tile is *ready* once its own data and its neighbours' heights are in

A neighbour is fetched once and serves every tile beside it: it is looked up among the
neighbour heights kept, the tiles fetched (ready or waiting) and the stand-ins; a neighbour
that is itself wanted as a tile is not fetched twice (its TILE job moves up instead), and one
whose source has no ortho photo is the whole tile, so asked for as a tile later it is not
fetched again.  The neighbours of a tile load in parallel, as the blocking frame fetches
(every tile, then the neighbours, ``fetch_workers`` at a time): the same set of fetches, plus
the stand-ins, for which the pipeline gives the loader ``STAND_IN_WORKERS`` more workers
(renderer/gpu/tile_choice.py).  A neighbour that fails is extrapolated (None, as TileTextures
does).

``get(tile)`` of a ready tile gives ``(data, known)`` with ``known`` the dict
``TileTextures.get`` takes, so the upload never asks the source for anything; of any other
tile None: a frame never waits.  ``request`` replaces the queue with the latest frame's order
(tiles no frame wants any more leave it, those in flight finish); ``add`` appends a tile.
``arrivals`` counts tiles and stand-ins that became drawable and ``on_arrival`` (any thread) is
called after each job that made one, e.g. to wake a viewer that sleeps.  Stand-ins
(``request(..., coarse=...)``) load without the apron (one fetch each; ``stand_in`` gives them,
``get`` does not; asked for as a tile, one gets its neighbours then, its data is not fetched
again).  A fetch of a tile or stand-in that raises is kept and raised to the next caller of
``raise_error`` (the tile is asked for again by the next ``request``).  Memory: ``capacity``
ready tiles, stand-ins and waiting tiles each, ``4 * capacity`` neighbour heights (LRU).  No GL
here: the pipeline uploads (renderer/gpu/pipeline.py).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable

from shaderkit.renderer.errors import SourceReadError, TileServerError

from .apron import neighbour_ids
from .geo import TileId
from .tiledata import TileData

COARSE, TILE, NEIGHBOUR = "coarse", "tile", "neighbour"
_ABSENT = object()   # "not in memory" (None is a neighbour that failed: extrapolated)


def _neighbours(tile: TileId) -> list[TileId]:
    """The same-zoom edge neighbours that exist, each once (east is west at zoom 1)."""
    return list(dict.fromkeys(n for n in neighbour_ids(tile).values() if n is not None))


def _heights_only(data: TileData) -> TileData:
    return TileData(data.tile, data.height_rgb, None, data.valid)


def _bounded(store: OrderedDict, limit: int) -> None:
    while len(store) > limit:
        store.popitem(last=False)


class TileLoader:
    def __init__(self, source, *, workers: int = 4, neighbours: bool = True, capacity: int = 1024,
                 on_arrival: Callable[[], None] | None = None):
        self.source = source
        self.neighbours = neighbours
        self.capacity = max(int(capacity), 16)
        self.on_arrival = on_arrival
        self.arrivals = 0
        self.fetches = 0
        self._lock = threading.Condition()
        self._jobs: dict[tuple[str, TileId], tuple] = {}     # (kind, tile) -> rank (lowest first)
        self._flight: set[tuple[str, TileId]] = set()
        self._rank: dict[TileId, tuple] = {}                # wanted now: (1, order) or (2, added)
        self._ready: OrderedDict[TileId, tuple] = OrderedDict()    # tile -> (data, known)
        self._waiting: OrderedDict[TileId, TileData] = OrderedDict()   # fetched, neighbours pending
        self._coarse: OrderedDict[TileId, tuple] = OrderedDict()   # stand-ins loaded without the apron
        self._heights: OrderedDict[TileId, TileData | None] = OrderedDict()   # neighbours, heights only
        self._whole: set[TileId] = set()   # those of _heights that are the whole tile (no ortho)
        self._error: BaseException | None = None
        self._closed = False
        self._threads = [threading.Thread(target=self._work, name=f"tile-loader-{i}", daemon=True)
                         for i in range(max(int(workers), 1))]
        for thread in self._threads:
            thread.start()

    # -- the frame's side -----------------------------------------------------------------------
    def request(self, tiles: Iterable[TileId], coarse: Iterable[TileId] = ()) -> int:
        """Wanted now, in this order (replaces the queue); returns how many are not ready yet.
        ``coarse``: stand-ins wanted ahead of them, loaded without the neighbours' apron (one
        fetch each; ``stand_in`` gives them, ``get`` does not).  A tile whose data is in (a
        stand-in's, a neighbour's whole tile) is not fetched again: it waits for its neighbours."""
        tiles = list(dict.fromkeys(TileId(*t) for t in tiles))
        wanted = set(tiles)
        with self._lock:
            self._rank = {t: (1, i) for i, t in enumerate(tiles)}
            self._jobs = {}
            first = [t for t in dict.fromkeys(TileId(*t) for t in coarse)
                     if t not in wanted and t not in self._ready and t not in self._coarse]
            for i, tile in enumerate(first):
                if (COARSE, tile) not in self._flight:
                    self._jobs[(COARSE, tile)] = (0, i, 0)
            for tile in tiles:
                self._want(tile)
            for tile in tiles:   # then the waiting tiles' neighbours (a wanted one: its TILE job)
                self._complete_or_plan(tile)
            self._lock.notify_all()
            return sum(t not in self._ready for t in tiles)

    def add(self, tile: TileId) -> None:
        """Wanted too (after the queue): an ancestor that stands in for empty tiles."""
        tile = TileId(*tile)
        with self._lock:
            self._rank.setdefault(tile, (2, len(self._rank)))
            self._want(tile)
            self._complete_or_plan(tile)
            self._lock.notify_all()

    def get(self, tile: TileId):
        """``(data, known)`` of a ready tile, else None (never waits)."""
        with self._lock:
            return self._ready.get(TileId(*tile))

    def stand_in(self, tile: TileId):
        """``(data, known, coarse)`` of a tile ready to stand in for its descendants: a ready one
        (``coarse`` False), else one loaded without its apron (True); None if neither."""
        tile = TileId(*tile)
        with self._lock:
            hit = self._ready.get(tile)
            if hit is not None:
                return (*hit, False)
            hit = self._coarse.get(tile)
            if hit is not None:
                self._coarse.move_to_end(tile)
                return (*hit, True)
            return None

    def ready(self, tile: TileId) -> bool:
        with self._lock:
            return TileId(*tile) in self._ready

    def put(self, data: TileData, known: dict | None = None) -> None:
        """A tile fetched elsewhere (a frame that waited), ``known`` its neighbours (None: absent)."""
        tile = TileId(*data.tile)
        known = {tile: data, **{k: v for k, v in (known or {}).items()}}
        with self._lock:
            self._waiting.pop(tile, None)
            self._store_ready(tile, data, known)
            for n, value in known.items():   # they serve later tiles as neighbours too
                if n != tile and value is not None and n not in self._heights:
                    self._keep_heights(n, value)

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self._jobs) + len(self._flight)

    def raise_error(self) -> None:
        with self._lock:
            error, self._error = self._error, None
        if error is not None:
            raise error

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Until nothing is queued or in flight (tests, screenshots); False on the timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: not self._jobs and not self._flight, timeout)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._jobs.clear()
            self._lock.notify_all()
        for thread in self._threads:
            thread.join(10)

    # -- planning (under the lock) -----------------------------------------------------------------
    def _want(self, tile: TileId) -> None:
        """A TILE job for a wanted tile unless it is ready, in flight or its data is in already
        (a stand-in's: it only lacks its neighbours then, or nothing if empty)."""
        if tile in self._ready or tile in self._waiting:
            return
        hit = self._coarse.get(tile)
        data = hit[0] if hit is not None else self._heights.get(tile) if tile in self._whole else None
        if data is not None:
            if data.empty or not self.neighbours:
                self._store_ready(tile, data, {tile: data})
                self.arrivals += 1
            else:
                self._waiting[tile] = data
        elif (TILE, tile) not in self._flight:
            self._jobs[(TILE, tile)] = (*self._rank[tile], 0)

    def _complete_or_plan(self, tile: TileId) -> None:
        if tile in self._waiting and not self._ready_if_complete(tile):
            self._plan_neighbours(tile)

    def _in_memory(self, tile: TileId):
        """The tile's heights as a neighbour: data, None (failed: extrapolated) or _ABSENT."""
        for store in (self._heights, self._waiting):
            if tile in store:
                return store[tile]
        for store in (self._ready, self._coarse):
            if tile in store:
                return store[tile][0]
        return _ABSENT

    def _coming(self, tile: TileId) -> bool:
        """Whether a fetch in flight brings ``tile``'s heights."""
        return any((kind, tile) in self._flight for kind in (COARSE, TILE, NEIGHBOUR))

    def _plan_neighbours(self, tile: TileId) -> None:
        """Jobs for the neighbours a waiting tile lacks, ranked just behind it: a neighbour
        wanted as a tile moves its TILE job up instead (one fetch serves both).  A tile no frame
        wants now plans nothing (it waits until it is wanted again)."""
        own = self._rank.get(tile)
        if own is None:
            return
        rank = (*own, 1)
        for n in _neighbours(tile):
            if self._in_memory(n) is not _ABSENT or self._coming(n):
                continue
            for kind in (COARSE, TILE, NEIGHBOUR):
                if (kind, n) in self._jobs:
                    self._jobs[(kind, n)] = min(self._jobs[(kind, n)], rank)
                    break
            else:
                self._jobs[(NEIGHBOUR, n)] = rank

    def _ready_if_complete(self, tile: TileId) -> bool:
        """A waiting tile whose neighbours are all in becomes ready."""
        data = self._waiting[tile]
        known = {tile: data}
        for n in _neighbours(tile):
            value = self._in_memory(n)
            if value is _ABSENT:
                return False
            known[n] = value
        del self._waiting[tile]
        self._store_ready(tile, data, known)
        self.arrivals += 1
        return True

    def _keep_heights(self, tile: TileId, data: TileData | None) -> None:
        """A neighbour's heights (None: it failed); the whole tile where it has no ortho photo
        (then it serves as the tile too: asked for later, it is not fetched again)."""
        whole = data is not None and data.ortho is None
        self._heights[tile] = data if whole or data is None else _heights_only(data)
        self._heights.move_to_end(tile)
        if whole:
            self._whole.add(tile)
        else:
            self._whole.discard(tile)
        while len(self._heights) > 4 * self.capacity:
            self._whole.discard(self._heights.popitem(last=False)[0])

    def _store_ready(self, tile, data, known) -> None:
        self._coarse.pop(tile, None)
        self._ready[tile] = (data, known)
        self._ready.move_to_end(tile)
        _bounded(self._ready, self.capacity)

    def _arrived(self, kind: str, tile: TileId, data: TileData | None) -> bool:
        """A fetch's result stored; whether something new can be drawn."""
        before = self.arrivals
        if kind == COARSE:
            known = {tile: data}
            if not data.empty:   # a stand-in: its apron extrapolated, no neighbour fetched
                known.update((n, None) for n in _neighbours(tile))
            self._coarse[tile] = (data, known)
            self._coarse.move_to_end(tile)
            _bounded(self._coarse, self.capacity)
            self.arrivals += 1
        elif kind == TILE:
            if data.empty or not self.neighbours:
                self._store_ready(tile, data, {tile: data})
                self.arrivals += 1
            else:
                self._waiting[tile] = data
                self._waiting.move_to_end(tile)
                _bounded(self._waiting, self.capacity)
                self._complete_or_plan(tile)
        else:
            self._keep_heights(tile, data)
        for n in _neighbours(tile):   # the tiles beside it that waited for it
            if n in self._waiting:
                self._ready_if_complete(n)
        return self.arrivals != before

    # -- the workers ------------------------------------------------------------------------------
    def _fetch(self, kind: str, tile: TileId) -> TileData | None:
        with self._lock:
            self.fetches += 1
        try:
            return self.source.fetch(tile)
        except (TileServerError, SourceReadError):
            if kind != NEIGHBOUR:
                raise
            return None   # a neighbour that fails: extrapolated (as TileTextures)

    def _work(self) -> None:
        while True:
            with self._lock:
                self._lock.wait_for(lambda: self._jobs or self._closed)
                if self._closed:
                    return
                job = min(self._jobs, key=self._jobs.__getitem__)
                del self._jobs[job]
                self._flight.add(job)
            kind, tile = job
            try:
                data = self._fetch(kind, tile)
            except BaseException as err:   # noqa: BLE001 - kept for the frame's thread
                with self._lock:
                    self._flight.discard(job)
                    self._error = self._error or err
                    self._lock.notify_all()
                continue
            with self._lock:
                self._flight.discard(job)
                if self._closed:
                    return
                drawable = self._arrived(kind, tile, data)
                self._lock.notify_all()
            callback = self.on_arrival
            if drawable and callback is not None:
                try:
                    callback()
                except Exception:   # noqa: BLE001, S110 - a viewer shutting down: nothing to wake
                    pass
