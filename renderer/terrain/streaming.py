"""Tiles streamed on worker threads: a frame asks for tiles and draws what has arrived.

``TileLoader(source)`` keeps a queue of wanted tiles (``request``: the latest frame's order,
nearest first; tiles no frame wants any more leave the queue, those in flight finish) and worker
threads that fetch a tile and then, for the height apron (terrain/apron.py), its four same-zoom
neighbours (heights only; a neighbour that fails is extrapolated, as TileTextures does).  A tile
is *ready* once all of that is in: ``get(tile)`` then gives ``(data, known)`` with ``known``
the dict ``TileTextures.get`` takes, so the upload never asks the source for anything.  A frame
never waits: ``get`` of a tile that is not ready is None.  ``arrivals`` counts ready tiles and
``on_arrival`` (any thread) is called after each, e.g. to wake a viewer that sleeps.  A fetch
``request(tiles, coarse=...)``: stand-ins wanted ahead of the tiles, loaded with no neighbour
(one fetch each, the apron extrapolated; ``stand_in`` gives them, ``get`` does not).  A fetch
that raises is kept and raised to the next caller of ``raise_error`` (the tile is asked for
again by the next ``request``).  No GL here: the pipeline uploads (renderer/gpu/pipeline.py).
"""

from __future__ import annotations

import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable

from shaderkit.renderer.errors import SourceReadError, TileServerError

from .apron import neighbour_ids
from .geo import TileId
from .tiledata import TileData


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
        self._queue: deque[TileId] = deque()
        self._queued: set[TileId] = set()
        self._flight: set[TileId] = set()
        self._ready: OrderedDict[TileId, tuple] = OrderedDict()   # tile -> (data, known)
        self._coarse: OrderedDict[TileId, tuple] = OrderedDict()  # stand-ins loaded without the apron
        self._coarse_queued: set[TileId] = set()
        self._heights: OrderedDict[TileId, TileData | None] = OrderedDict()   # neighbours, heights only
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
        fetch each; ``stand_in`` gives them, ``get`` does not: asked for as a tile, one loads again
        with its apron)."""
        tiles = list(dict.fromkeys(TileId(*t) for t in tiles))
        wanted = set(tiles)
        with self._lock:
            want = [t for t in tiles if t not in self._ready]
            first = [t for t in dict.fromkeys(TileId(*t) for t in coarse)
                     if t not in wanted and t not in self._ready and t not in self._coarse]
            self._queue = deque(t for t in first + want if t not in self._flight)
            self._queued = set(self._queue)
            self._coarse_queued = set(first)
            for t in tiles:
                if t in self._ready:
                    self._ready.move_to_end(t)
            self._lock.notify_all()
            return len(want)

    def add(self, tile: TileId) -> None:
        """Wanted too (after the queue): an ancestor that stands in for empty tiles."""
        tile = TileId(*tile)
        with self._lock:
            if tile not in self._ready and tile not in self._flight and tile not in self._queued:
                self._queue.append(tile)
                self._queued.add(tile)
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
            self._store(tile, data, known)

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self._queue) + len(self._flight)

    def raise_error(self) -> None:
        with self._lock:
            error, self._error = self._error, None
        if error is not None:
            raise error

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Until nothing is queued or in flight (tests, screenshots); False on the timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: not self._queue and not self._flight, timeout)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._queue.clear()
            self._queued.clear()
            self._coarse_queued.clear()
            self._lock.notify_all()
        for thread in self._threads:
            thread.join(10)

    # -- the workers ------------------------------------------------------------------------------
    def _store(self, tile, data, known, coarse: bool = False) -> None:
        if coarse:
            self._coarse[tile] = (data, known)
            self._coarse.move_to_end(tile)
            while len(self._coarse) > self.capacity:
                self._coarse.popitem(last=False)
            return
        self._coarse.pop(tile, None)
        self._ready[tile] = (data, known)
        self._ready.move_to_end(tile)
        while len(self._ready) > self.capacity:
            self._ready.popitem(last=False)

    def _neighbour(self, tile: TileId, ready_data: dict) -> TileData | None:
        with self._lock:
            if tile in ready_data:
                return ready_data[tile]
            if tile in self._heights:
                self._heights.move_to_end(tile)
                return self._heights[tile]
            hit = self._ready.get(tile)
        if hit is not None:
            return hit[0]
        try:
            self.fetches += 1
            data = self.source.fetch(tile)
        except (TileServerError, SourceReadError):   # a neighbour that fails: extrapolated (as TileTextures)
            data = None
        else:
            data = TileData(data.tile, data.height_rgb, None, data.valid)   # heights only
        with self._lock:
            self._heights[tile] = data
            while len(self._heights) > 4 * self.capacity:
                self._heights.popitem(last=False)
        return data

    def _load(self, tile: TileId, coarse: bool = False) -> tuple:
        self.fetches += 1
        data = self.source.fetch(tile)
        known = {tile: data}
        if coarse and not data.empty:   # a stand-in: its apron extrapolated, no neighbour fetched
            known.update((n, None) for n in neighbour_ids(tile).values() if n is not None)
        elif self.neighbours and not data.empty:
            for n in neighbour_ids(tile).values():
                if self._closed:   # shutting down: the result is dropped anyway
                    break
                if n is not None:
                    known[n] = self._neighbour(n, known)
        return data, known

    def _work(self) -> None:
        while True:
            with self._lock:
                self._lock.wait_for(lambda: self._queue or self._closed)
                if self._closed:
                    return
                tile = self._queue.popleft()
                self._queued.discard(tile)
                coarse = tile in self._coarse_queued
                self._coarse_queued.discard(tile)
                self._flight.add(tile)
            try:
                data, known = self._load(tile, coarse)
            except BaseException as err:   # noqa: BLE001 - kept for the frame's thread
                with self._lock:
                    self._flight.discard(tile)
                    self._error = self._error or err
                    self._lock.notify_all()
                continue
            with self._lock:
                self._flight.discard(tile)
                if self._closed:
                    return
                self._store(tile, data, known, coarse)
                self.arrivals += 1
                self._lock.notify_all()
            callback = self.on_arrival
            if callback is not None:
                try:
                    callback()
                except Exception:   # noqa: BLE001, S110 - a viewer shutting down: nothing to wake
                    pass
