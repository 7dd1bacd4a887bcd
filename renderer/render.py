"""The render job: a scene request + settings -> one PNG (or a labelled contact sheet of overlays).

Without ``dem`` / ``tiles`` it renders the embedded DEM (matplotlib's Jacksboro fault) from its
own preset, with no network.  Progress and timings go to ``log`` (stderr by default); the image
gets the data attribution in its bottom-right corner.  ``cli.py render`` / ``profile`` fill a
``SceneRequest`` and ``RenderSettings`` from their options (shaderkit.cli.render).
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from shaderkit.errors import ShaderkitError, UsageError
from shaderkit.renderer.scene.presets import (
    DEFAULT_PRESET,
    PRESETS,
    REGIONS,
    preset,
    preset_camera,
    preset_names,
)
from shaderkit.renderer.scene.settings import OVERLAY_NAMES, RenderSettings

MAX_SIDE = 8192
DEFAULT_SIZE = (1280, 720)
AUSTRIA_PRESET = "grossglockner"
# the original's dates are local (Vienna) time; each preset's region has its own zone
PRESET_ZONES = {name: REGIONS[p.region].zone for name, p in PRESETS.items()}
DEFAULT_ZONE = "Europe/Vienna"
DEFAULT_SUN_ALGORITHM = "spa"  # NREL SPA; "suncalc" reproduces the original's port
SUN_ALGORITHMS = ("spa", "suncalc")


def _stderr(message: str) -> None:
    print(message, file=sys.stderr)


@dataclass(frozen=True)
class SceneRequest:
    """What to render, apart from the RenderSettings: data, camera preset, size, sun time, URL.

    ``dem`` and ``tiles`` exclude each other (neither: the embedded DEM); ``date`` is ISO text,
    local time in ``tz`` (default: the preset's region) unless it carries an offset; ``url`` is
    a web-build URL or its query, applied last (it wins over the rest).
    """

    dem: str | None = None
    tiles: str | None = None
    ortho: str | None = None
    cache_dir: str | None = None
    preset: str | None = None
    size: tuple[int, int] = DEFAULT_SIZE
    date: str | None = None
    tz: str | None = None
    url: str | None = None
    sun_algorithm: str = DEFAULT_SUN_ALGORITHM
    fixed_light: bool = False  # the UBO's fixed light instead of the region's default time

    def __post_init__(self):
        if self.dem and self.tiles:
            raise UsageError("give a DEM or height tiles, not both")
        if self.sun_algorithm not in SUN_ALGORITHMS:
            raise UsageError(f"unknown sun algorithm {self.sun_algorithm!r} "
                             f"(choose from {', '.join(SUN_ALGORITHMS)})")
        w, h = self.size
        if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
            raise UsageError(f"size {w}x{h}: width and height must be 1..{MAX_SIDE} pixels")


def _source(request: SceneRequest):
    from shaderkit.renderer.terrain.tilesource import (
        CombinedTileSource,
        FolderTileSource,
        check_tile_folder,
        open_dem_source,
        open_source,
    )

    if request.dem:
        source = open_dem_source(request.dem)
        if request.ortho:
            source = CombinedTileSource(source, FolderTileSource(request.ortho, heights=None))
        return source, False
    if request.tiles:
        text = str(request.tiles)
        if text != "alpinemaps" and not text.startswith(("http://", "https://")):
            check_tile_folder(text)
        return open_source(request.tiles, ortho=request.ortho, cache_dir=request.cache_dir), False
    return open_source(None, ortho=request.ortho), True


def _lonlat_of(coverage) -> tuple[float, float, float, float]:
    from shaderkit.renderer.terrain.geo import mercator_to_lonlat

    w, s = mercator_to_lonlat(coverage.xmin, coverage.ymin)
    e, n = mercator_to_lonlat(coverage.xmax, coverage.ymax)
    return float(w), float(s), float(e), float(n)


def _inside(spec, coverage) -> bool:
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    x, y, _ = lat_lon_alt_to_world(*spec.point)
    return coverage.xmin <= x <= coverage.xmax and coverage.ymin <= y <= coverage.ymax


def format_bounds(lonlat) -> str:
    w, s, e, n = lonlat
    return f"lon {w:.4f}..{e:.4f}, lat {s:.4f}..{n:.4f}"


def _camera(request: SceneRequest, source, embedded: bool):
    name = request.preset or (DEFAULT_PRESET if embedded else AUSTRIA_PRESET)
    spec = preset(name)  # UsageError listing the valid presets
    coverage = getattr(source, "coverage", None)
    if coverage is not None and not _inside(spec, coverage):
        region = REGIONS[spec.region]
        here = [n for n in preset_names() if _inside(PRESETS[n], coverage)]
        others = (f"presets on this data: {', '.join(here)}" if here
                  else "no preset lies on this data (give --url with campos/lookat)")
        raise UsageError(f"preset {name!r} ({region.title}) lies outside the data of {source.name} "
                         f"({format_bounds(_lonlat_of(coverage))}); for {region.title} use "
                         f"{region.data_hint}; {others}")
    return name, preset_camera(name, request.size)


def default_date(preset_name: str) -> str:
    """The preset's region's default sun time (local), shown by --help."""
    return REGIONS[PRESETS[preset_name].region].default_date


def _sun(request: SceneRequest, preset_name: str, camera, log):
    if request.fixed_light and not request.date:
        return None
    from shaderkit.renderer.scene.sun import parse_time, sun_position

    date = request.date or default_date(preset_name)
    when = parse_time(date, None) if re.search(r"(Z|[+-]\d\d:?\d\d)$", date.strip()) \
        else parse_time(date, request.tz or PRESET_ZONES.get(preset_name, DEFAULT_ZONE))
    lat, lon, _ = (float(v) for v in camera.lat_lon_alt())
    pos = sun_position(when, lat, lon, algorithm=request.sun_algorithm)
    log(f"render: sun at {when.isoformat()}{'' if request.date else ' (the preset default; --date)'} "
        f"({request.sun_algorithm}): azimuth {float(pos.azimuth):.2f} deg, "
        f"elevation {float(pos.elevation):.2f} deg")
    return tuple(float(v) for v in pos.sun_light_dir())


def check_output(out, *, mkdir: bool = False) -> Path:
    """Fail before rendering when ``out`` cannot be written: a folder, a missing parent folder
    (created with ``mkdir``), an unwritable place."""
    path = Path(out)
    if str(out) == "" or path.is_dir():
        raise UsageError(f"--out {out}: is a directory; give a file name (e.g. {path / 'terrain.png'})")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        if not mkdir:
            raise UsageError(f"--out {out}: folder {parent} does not exist (create it, or add --mkdir)")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise UsageError(f"--out {out}: cannot create {parent}: {err.strerror or err}") from None
    if not parent.is_dir():
        raise UsageError(f"--out {out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise UsageError(f"--out {out}: not writable (permission denied)")
    return path


def explain_empty(source, camera, selection_stats=None) -> str:
    """Why a frame has no drawable tile, in one line."""
    from shaderkit.renderer.terrain.geo import mercator_to_lonlat

    eye = camera.position
    lon, lat = (float(v) for v in mercator_to_lonlat(eye[0], eye[1]))
    where = f"the camera at lon {lon:.4f}, lat {lat:.4f}"
    coverage = getattr(source, "coverage", None)
    if coverage is not None:
        bounds = format_bounds(_lonlat_of(coverage))
        inside = coverage.xmin <= eye[0] <= coverage.xmax and coverage.ymin <= eye[1] <= coverage.ymax
        if not inside:
            return (f"no tile to draw: {where} looks at nothing of {source.name}: the view is outside "
                    f"the DEM's bounds ({bounds})")
        return f"no tile to draw: no data under {where} in {source.name} (bounds {bounds}; nodata there?)"
    root = getattr(source, "root", None)
    if root is not None:
        return (f"no tile to draw: {source.name} has no height tile under {where} (is {root} a "
                "{z}/{x}/{y}.png tile tree covering the view? tiles are TMS, y from the south)")
    return f"no tile to draw: {source.name} returned no height tile under {where}"


def build_scene(settings: RenderSettings, request: SceneRequest = SceneRequest(), *,
                log: Callable[[str], None] = _stderr):
    """(source, preset name, camera, settings): the data opened, the camera at its preset, and
    ``settings`` with the sun of ``request.date`` and then the URL state applied."""
    source, embedded = _source(request)
    preset_name, camera = _camera(request, source, embedded)
    sun = _sun(request, preset_name, camera, log)
    if sun is not None:
        settings = settings.replace(sun_light_dir=sun)
    if request.url:
        from shaderkit.renderer.scene.render_url import apply_url

        zone = request.tz or PRESET_ZONES.get(preset_name, DEFAULT_ZONE)
        camera, settings, notes = apply_url(request.url, camera, settings, zone)
        for note in notes:
            log(f"render: --url: {note}")
    return source, preset_name, camera, settings


def _render_all(pipeline, ctx, camera, base, overlays, log):
    images, kinds = [], set()
    for mode in overlays:
        frame = pipeline.render(camera, base.for_overlay(mode))
        if frame.stats.tiles == 0:
            raise UsageError(explain_empty(pipeline.source, camera, frame.stats.selection))
        images.append(frame.image)
        kinds |= frame.albedo_kinds
        s = frame.stats
        log(f"render: overlay {mode} ({OVERLAY_NAMES[mode]}): {s.tiles} tiles, "
            f"{s.triangles} triangles, {s.total_ms:.0f} ms (driver: link {s.driver_link_ms:.0f} ms, "
            f"first draw {s.driver_first_draw_ms:.0f} ms)")
        if ctx.error != "GL_NO_ERROR":
            raise ShaderkitError(f"GL error after rendering: {ctx.error}")
    return images, kinds


def _write(out, attribution, source, overlays, images, kinds, log) -> None:
    from .contact_sheet import annotate, attribution_lines, contact_sheet, save_png

    credit = [attribution] if attribution else attribution_lines(source, kinds)
    if len(images) == 1:
        image = annotate(images[0], credit)
    else:
        image = contact_sheet(images, [f"{m} {OVERLAY_NAMES[m]}" for m in overlays], footer=credit)
    try:
        save_png(image, out)
    except OSError as err:
        raise ShaderkitError(f"cannot write {out}: {err.strerror or err}") from None
    log(f"render: wrote {out} ({image.shape[1]}x{image.shape[0]})")


def _watch(url, limit, pipeline, frame_job, log) -> None:
    """Re-render on every revision the server publishes; the frame loop never waits on HTTP."""
    from shaderkit.renderer.reload.apply import HotReload
    from shaderkit.renderer.reload.client import ReloadClient

    client = ReloadClient(url, targets=(pipeline.cache.target,), name="render --watch").start()
    hot, rewrites = HotReload(client, pipeline.cache), 0
    log(f"render: watching {url} (Ctrl+C stops)")
    try:
        while not limit or rewrites < limit:
            report = hot.frame_boundary()
            if report is None or not report.swapped:
                time.sleep(0.02)
                continue
            log(f"render: revision {hot.revision.number}: {len(report.swapped)} program(s) swapped, "
                f"{len(report.failed)} kept their last good version")
            frame_job()
            rewrites += 1
    except KeyboardInterrupt:
        pass
    finally:
        client.stop()


def render_png(settings: RenderSettings, request: SceneRequest, out: str, *,
               overlays: list[int] | None = None, attribution: str | None = None,
               watch: str | None = None, watch_limit: int = 0, mkdir: bool = False,
               log: Callable[[str], None] = _stderr) -> None:
    """Render the scene to ``out``: one image of ``settings.overlay`` (after the URL state) when
    ``overlays`` is None, else each of ``overlays`` (several: a contact sheet).  ``watch``: keep
    re-rendering on every new shader revision from that server or bundle URL (``watch_limit``
    rewrites, 0: until Ctrl+C).  ``out`` is checked before anything renders (``mkdir``: create a
    missing folder); no drawable tile is a UsageError naming why, and nothing is written."""
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline

    started = time.perf_counter()
    check_output(out, mkdir=mkdir)
    source, preset_name, camera, base = build_scene(settings, request, log=log)
    overlays = [base.overlay] if overlays is None else list(overlays)
    log(f"render: {source.name}, preset {preset_name}, {request.size[0]}x{request.size[1]}, "
        f"{len(overlays)} overlay(s)")
    ctx = create_context()
    pipeline = Pipeline(ctx, source)

    def frame_job():
        images, kinds = _render_all(pipeline, ctx, camera, base, overlays, log)
        _write(out, attribution, source, overlays, images, kinds, log)

    try:
        frame_job()
        log(f"render: done in {time.perf_counter() - started:.1f} s")
        if watch:
            _watch(watch, watch_limit, pipeline, frame_job, log)
    finally:
        pipeline.release()
        ctx.release()


def check_frame_counts(frames: int, warmup: int) -> None:
    if not 1 <= frames <= 10000 or not 0 <= warmup <= 100:
        raise UsageError("--frames must be 1..10000 and --warmup 0..100")


def profile_scene(settings: RenderSettings, request: SceneRequest = SceneRequest(), *,
                  frames: int = 60, warmup: int = 2, log: Callable[[str], None] = _stderr,
                  tick: Callable[[int], None] | None = None) -> dict:
    """The frame profiler's summary (gpu.profiler) over ``frames`` timed frames of the scene."""
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.profiler import FrameProfiler, profile_frames, profiled_pipeline

    check_frame_counts(frames, warmup)
    source, _, camera, settings = build_scene(settings, request, log=log)
    ctx = create_context()
    profiler = FrameProfiler(ctx)
    pipeline = profiled_pipeline(ctx, source, profiler)
    try:
        profile_frames(pipeline, profiler, camera, settings, frames, warmup, tick)
        if ctx.error != "GL_NO_ERROR":
            raise ShaderkitError(f"GL error after profiling: {ctx.error}")
    finally:
        pipeline.release()
        profiler.release()
        ctx.release()
    return profiler.summary()
