"""A tile pyramid from a DEM: the original's ``{z}/{x}/{y}.png`` 65 x 65 height tiles (TMS y, the
encoding of heights.py), written in parallel, resumable, with a ``metadata.json``.

    build_pyramid(dem, out, zooms=(lo, hi), bounds=(w, s, e, n), jobs=N) -> PyramidSummary

* tiles: every tile of the zoom range that meets ``bounds`` (lon/lat, default the DEM's); a
  sample over no data (TileData.valid False) has B = 255 (heights.with_nodata_flag; the original
  writes B = 0 and ignores B), so FolderTileSource gives the renderer the same mask;
  a tile with no sample on real data is not written (a missing file is an empty tile to every
  reader: FolderTileSource, HttpTileSource behind nginx, the original);
* parallel: ``jobs`` processes make tiles: this one and ``jobs - 1`` helpers (spawned; each opens
  the DEM once, reads only its tiles' windows, writes its tiles itself and sends back only sizes).
  Every tile is independent of the others (no zoom is built from another), so helpers take chunks
  from the coarse end of the list and this process from the fine end.  A helper costs a start-up
  (interpreter, numpy/rasterio imports, the DEM opened: ~0.5 s CPU, 0.5-1 s wall on the 2-core dev
  box), so a build gets one helper per ``MIN_TILES_PER_HELPER`` tiles to make at most, and none
  below that: it runs inline (``helpers_for``).  A helper is faster only with a core to itself:
  where other jobs keep the cores busy (and the kernel shares CPU time between sessions,
  autogroup) it adds its start-up and no CPU time, and ``jobs=1`` is the faster choice;
* resumable: a tile whose file exists is not regenerated, every file is written atomically
  (temporary name, then rename), so an interrupted run leaves no broken tile and a rerun writes
  only what is missing; Ctrl-C: helpers ignore SIGINT, this process cancels the work not started
  and waits only for the chunks in flight;
* ``metadata.json``: bounds (lon/lat and Mercator), zoom range, tile size, encoding, scheme,
  the source and its CRS.  FolderTileSource reads it back: coverage, max zoom and height ranges,
  so ``render --tiles DIR`` selects the same tiles as ``render --dem FILE``.

The folder is plain static files: any static server (nginx, the original's tile server layout
``/{z}/{x}/{y}.png``) serves it unchanged.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from shaderkit.renderer.errors import UsageError

from .geo import Bounds, TileId, mercator_bounds_of_lonlat, tile_for_world
from .heights import TILE_SIZE
from .tilesource import METADATA_NAME, read_metadata

PATTERN = "{z}/{x}/{y}.png"
CHUNK = 32  # tiles per helper work item (~60 ms of the Austria DEM's tiles)
PARENT_CHUNK = 16  # this process's own item: it refills its helpers twice per helper item
IN_FLIGHT_PER_HELPER = 2  # one running, one queued: a helper never waits for this process
# A helper pays for itself once the build is well beyond what this process makes while the helper
# starts (~0.5 s idle).  bench tiles --break-even, quiet 2-core box, Austria (~2 ms a tile): jobs 2
# against 1 with the helper forced is 0.62x at 142 tiles, 0.98x at 279, 1.04x at 391, 1.17x at 475,
# 1.35x at 671, 1.53x at 1331.  Slower tiles (windowed reads of a big DEM) break even sooner.
MIN_TILES_PER_HELPER = 500


@dataclass
class PyramidSummary:
    tiles: int = 0  # tiles of the range that meet the bounds
    written: int = 0
    existing: int = 0  # already there (resumed)
    nodata: int = 0  # no sample on real data: not written
    bytes: int = 0  # PNG bytes written
    seconds: float = 0.0
    jobs: int = 1  # as asked
    processes: int = 1  # that made tiles: this one and its helpers (helpers_for)
    by_helpers: int = 0  # tiles the helpers made (written or found without data)
    zooms: tuple[int, int] = (0, 0)
    per_zoom: dict = field(default_factory=dict)

    @property
    def tiles_per_s(self) -> float:
        return self.written / self.seconds if self.seconds > 0 else 0.0

    @property
    def mb_per_s(self) -> float:
        return self.bytes / 1e6 / self.seconds if self.seconds > 0 else 0.0

    def line(self) -> str:
        return (f"tiles: {self.written} written, {self.existing} already there, {self.nodata} without data "
                f"(of {self.tiles}, zoom {self.zooms[0]}-{self.zooms[1]}) in {self.seconds:.1f} s: "
                f"{self.tiles_per_s:.0f} tiles/s, {self.mb_per_s:.2f} MB/s, "
                f"{self.processes} process(es) (jobs {self.jobs})")


def parse_zoom_range(text: str) -> tuple[int, int]:
    parts = str(text).split("-")
    try:
        lo, hi = (int(parts[0]), int(parts[-1])) if len(parts) in (1, 2) else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or not 0 <= lo <= hi <= 22:
        raise UsageError(f"--zoom {text!r}: expected MIN-MAX (or one zoom), 0 <= MIN <= MAX <= 22")
    return lo, hi


def parse_bounds(text: str) -> Bounds:
    try:
        w, s, e, n = (float(v) for v in str(text).split(","))
    except ValueError:
        raise UsageError(f"--bounds {text!r}: expected W,S,E,N in degrees") from None
    if not (-180.0 <= w < e <= 180.0 and -90.0 <= s < n <= 90.0):
        raise UsageError(f"--bounds {text!r}: need -180 <= W < E <= 180 and -90 <= S < N <= 90")
    return Bounds(w, s, e, n)


def tiles_in(bounds: Bounds, zooms: tuple[int, int]) -> list[TileId]:
    """Every tile of the zoom range meeting the lon/lat bounds, coarse zooms first."""
    m = mercator_bounds_of_lonlat(bounds)
    out = []
    eps = 1e-6
    for z in range(zooms[0], zooms[1] + 1):
        lo = tile_for_world(m.xmin + eps, m.ymin + eps, z)
        hi = tile_for_world(m.xmax - eps, m.ymax - eps, z)
        out.extend(TileId(z, x, y) for x in range(lo.x, hi.x + 1) for y in range(lo.y, hi.y + 1))
    return out


def tile_path(root: Path, tile: TileId) -> Path:
    return root / str(tile.z) / str(tile.x) / f"{tile.y}.png"


# --- the worker side ---------------------------------------------------------------------------

_SOURCE = None


def _open_source(dem: str):
    from .tilesource import open_dem_source

    return open_dem_source(dem, cache_size=8)


def _init_worker(dem: str) -> None:
    global _SOURCE
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the parent's to handle (it stops us)
    _SOURCE = _open_source(dem)


def _ready() -> int:
    """A helper's first item: its result says the helper is up (imports done, DEM open)."""
    return os.getpid()


def _make_tiles(root: str, tiles: list[tuple[int, int, int]], source=None) -> list[tuple[int, int, int]]:
    """Generate and write ``tiles``; (zoom, written bytes or -1 for no data, 0 = already there)."""
    from shaderkit.renderer.errors import NoDataTileError

    from .heights import with_nodata_flag, write_height_png
    from .tilesource import _write_atomic

    source = source or _SOURCE
    out = []
    base = Path(root)
    for t in tiles:
        tile = TileId(*t)
        path = tile_path(base, tile)
        if path.exists():
            out.append((tile.z, 0, 1))
            continue
        try:
            data = source.height_tile(tile)
        except NoDataTileError:
            out.append((tile.z, -1, 0))
            continue
        png = write_height_png(with_nodata_flag(data.height_rgb, data.valid))
        _write_atomic(path, png)
        out.append((tile.z, len(png), 0))
    return out


# --- the driver --------------------------------------------------------------------------------

def helpers_for(todo: int, jobs: int, min_tiles_per_helper: int = MIN_TILES_PER_HELPER) -> int:
    """Helper processes for ``todo`` tiles with ``jobs`` processes in all: sized by the work, so a
    small build (or a resumed one with little left) does not wait for helpers it does not need."""
    return max(0, min(jobs - 1, todo // max(int(min_tiles_per_helper), 1)))


def _take(queue: deque, n: int, *, front: bool) -> list:
    pop = queue.popleft if front else queue.pop
    return [pop() for _ in range(min(n, len(queue)))]


@contextlib.contextmanager
def _sigint_ignored_in_children():
    """Helpers are spawned with SIGINT ignored (inherited through exec, kept by Python): a
    terminal's Ctrl-C reaches the whole process group, and a helper still importing would print a
    traceback of its own; the parent alone acts on it (it cancels the rest, see below)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _make_with_helpers(root: str, todo: list, source, dem: str, helpers: int, account) -> None:
    """``todo`` made by this process and ``helpers`` spawned ones.  This process does not wait
    idle: it makes tiles from the end of the list from the start (its source is open and warm), and
    feeds each helper from the front once that helper says it is up, so a slow start-up costs
    nothing but that helper's share.  An error or Ctrl-C cancels what has not started and waits
    only for the chunks in flight (each tile is written atomically: nothing half-written stays)."""
    import multiprocessing

    queue = deque(todo)
    pool = ProcessPoolExecutor(max_workers=helpers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker, initargs=(dem,))
    try:
        with _sigint_ignored_in_children():
            starting = {pool.submit(_ready) for _ in range(helpers)}  # spawns the helpers
        running: set = set()
        up = 0
        while queue or running:
            for future in [f for f in starting if f.done()]:
                starting.discard(future)
                future.result()  # a helper that failed to start fails the build
                up += 1
            for future in [f for f in running if f.done()]:
                running.discard(future)
                account(future.result(), True)
            while queue and len(running) < IN_FLIGHT_PER_HELPER * up:
                running.add(pool.submit(_make_tiles, root, _take(queue, CHUNK, front=True)))
            if queue:
                account(_make_tiles(root, _take(queue, PARENT_CHUNK, front=False), source))
            elif running:
                wait(running, return_when=FIRST_COMPLETED)
    finally:
        # helpers still starting when the work ran out: they exit once up (this waits for them)
        pool.shutdown(wait=True, cancel_futures=True)


def _progress(total: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - a dependency
        return None
    return tqdm(total=total, unit="tile", file=sys.stderr, desc="tiles", dynamic_ncols=True)


def write_metadata(root: Path, source, bounds: Bounds, zooms: tuple[int, int], summary: PyramidSummary) -> Path:
    m = mercator_bounds_of_lonlat(bounds)
    meta = {
        "format": "alpine-maps height tiles",
        "pattern": PATTERN,
        "scheme": "tms",  # y = 0 in the south
        "tile_size": TILE_SIZE,
        "encoding": ("raw = R * 256 + G, height = raw / 8 metres, B = 255 where the sample is no data "
                     "(extrapolated), else 0 (RGB PNG, row 0 = north)"),
        "nodata": "B = 255",
        "bounds": [bounds.xmin, bounds.ymin, bounds.xmax, bounds.ymax],
        "bounds_mercator": [m.xmin, m.ymin, m.xmax, m.ymax],
        "minzoom": zooms[0],
        "maxzoom": zooms[1],
        "source": getattr(source, "name", "?"),
        "crs": getattr(getattr(source, "dem", None), "crs", None),
        "resampling": "box-filtered level by zoom, bilinear between cell centres",
        "tiles": {"written": summary.written + summary.existing, "nodata": summary.nodata},
    }
    from .tilesource import _write_atomic

    path = root / METADATA_NAME
    _write_atomic(path, (json.dumps(meta, indent=1) + "\n").encode())
    return path


def build_pyramid(dem, out, *, zooms: tuple[int, int] | None = None, bounds: Bounds | None = None,
                  jobs: int | None = None, progress: bool | None = None,
                  log: Callable[[str], None] | None = None,
                  min_tiles_per_helper: int = MIN_TILES_PER_HELPER) -> PyramidSummary:
    """Write the pyramid of ``dem`` into ``out`` (created); see the module doc.
    ``min_tiles_per_helper``: 1 starts every helper ``jobs`` allows (tests, the break-even bench)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: is a file, not a folder")
    source = _open_source(str(dem))
    dem_bounds = Bounds(source.dem.west, source.dem.south, source.dem.east, source.dem.north)
    if zooms is None:
        zooms = (0, int(source.max_zoom))
    if bounds is None:
        bounds = dem_bounds
    elif not bounds.intersects(dem_bounds):
        raise UsageError(f"--bounds {tuple(bounds)} do not meet the DEM's bounds "
                         f"(lon {dem_bounds.xmin:.4f}..{dem_bounds.xmax:.4f}, "
                         f"lat {dem_bounds.ymin:.4f}..{dem_bounds.ymax:.4f})")
    else:
        bounds = Bounds(max(bounds.xmin, dem_bounds.xmin), max(bounds.ymin, dem_bounds.ymin),
                        min(bounds.xmax, dem_bounds.xmax), min(bounds.ymax, dem_bounds.ymax))
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {jobs}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"--out {out}: cannot create it ({err.strerror or err})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: not writable (permission denied)")
    tiles = tiles_in(bounds, zooms)
    summary = PyramidSummary(tiles=len(tiles), jobs=jobs, zooms=tuple(zooms))
    todo = [tuple(t) for t in tiles if not tile_path(out, t).exists()]
    summary.existing = len(tiles) - len(todo)
    bar = _progress(len(tiles), progress)
    if bar is not None:
        bar.update(summary.existing)
    started = time.perf_counter()

    def account(results, by_helper=False):
        if by_helper:
            summary.by_helpers += len(results)
        for z, size, existed in results:
            if existed:
                summary.existing += 1
            elif size < 0:
                summary.nodata += 1
            else:
                summary.written += 1
                summary.bytes += size
                summary.per_zoom[z] = summary.per_zoom.get(z, 0) + 1
        if bar is not None:
            bar.update(len(results))

    helpers = helpers_for(len(todo), jobs, min_tiles_per_helper)
    summary.processes = 1 + helpers
    try:
        if helpers == 0:
            for i in range(0, len(todo), CHUNK):
                account(_make_tiles(str(out), todo[i:i + CHUNK], source))
        else:
            _make_with_helpers(str(out), todo, source, str(dem), helpers, account)
    finally:
        if bar is not None:
            bar.close()
        source.close()
    summary.seconds = time.perf_counter() - started
    write_metadata(out, source, bounds, tuple(zooms), summary)
    if log is not None:
        log(summary.line())
    return summary


def summary_json(summary: PyramidSummary) -> dict:
    d = asdict(summary)
    d.update(tiles_per_s=summary.tiles_per_s, mb_per_s=summary.mb_per_s)
    return d


def iter_tile_files(root) -> Iterable[Path]:
    return sorted(Path(root).glob("*/*/*.png"))


__all__ = [
    "METADATA_NAME",
    "PyramidSummary",
    "build_pyramid",
    "parse_bounds",
    "parse_zoom_range",
    "read_metadata",
    "tiles_in",
]
