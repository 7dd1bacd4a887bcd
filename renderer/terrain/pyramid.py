"""A tile pyramid from a DEM: the original's ``{z}/{x}/{y}.png`` 65 x 65 height tiles (TMS y, the
encoding of heights.py), written in parallel, resumable, with a ``metadata.json``.

    build_pyramid(dem, out, zooms=(lo, hi), bounds=(w, s, e, n), jobs=N) -> PyramidSummary

* tiles: every tile of the zoom range that meets ``bounds`` (lon/lat, default the DEM's); a
  sample over no data (TileData.valid False) has B = 255 (heights.with_nodata_flag; the original
  writes B = 0 and ignores B), so FolderTileSource gives the renderer the same mask;
  a tile with no sample on real data is not written (a missing file is an empty tile to every
  reader: FolderTileSource, HttpTileSource behind nginx, the original);
* parallel: ``jobs`` worker processes (spawned; each opens the DEM once, reads only its tiles'
  windows, writes its tiles itself), tiles handed out in chunks, coarse zooms first;
* resumable: a tile whose file exists is not regenerated, every file is written atomically
  (temporary name, then rename), so an interrupted run leaves no broken tile and a rerun writes
  only what is missing;
* ``metadata.json``: bounds (lon/lat and Mercator), zoom range, tile size, encoding, scheme,
  the source and its CRS.  FolderTileSource reads it back: coverage, max zoom and height ranges,
  so ``render --tiles DIR`` selects the same tiles as ``render --dem FILE``.

The folder is plain static files: any static server (nginx, the original's tile server layout
``/{z}/{x}/{y}.png``) serves it unchanged.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

from shaderkit.renderer.errors import UsageError

from .geo import Bounds, TileId, mercator_bounds_of_lonlat, tile_for_world
from .heights import TILE_SIZE
from .tilesource import METADATA_NAME, read_metadata

PATTERN = "{z}/{x}/{y}.png"
CHUNK = 32


@dataclass
class PyramidSummary:
    tiles: int = 0  # tiles of the range that meet the bounds
    written: int = 0
    existing: int = 0  # already there (resumed)
    nodata: int = 0  # no sample on real data: not written
    bytes: int = 0  # PNG bytes written
    seconds: float = 0.0
    jobs: int = 1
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
                f"{self.tiles_per_s:.0f} tiles/s, {self.mb_per_s:.2f} MB/s, {self.jobs} job(s)")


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
    _SOURCE = _open_source(dem)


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
                  log: Callable[[str], None] | None = None) -> PyramidSummary:
    """Write the pyramid of ``dem`` into ``out`` (created); see the module doc."""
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

    def account(results):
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

    try:
        if jobs == 1 or len(todo) <= CHUNK:
            for i in range(0, len(todo), CHUNK):
                account(_make_tiles(str(out), todo[i:i + CHUNK], source))
        else:
            import multiprocessing

            chunks = [todo[i:i + CHUNK] for i in range(0, len(todo), CHUNK)]
            with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                     initializer=_init_worker, initargs=(str(dem),)) as pool:
                futures = [pool.submit(_make_tiles, str(out), chunk) for chunk in chunks]
                for future in as_completed(futures):
                    account(future.result())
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
