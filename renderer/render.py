"""The render job: a scene request + settings -> one PNG (or a labelled contact sheet of overlays).

Without ``dem`` / ``tiles`` it renders the embedded DEM (matplotlib's Jacksboro fault) from its
own preset, with no network.  Progress and timings go to ``log`` (stderr by default); the image
gets the data attribution in its bottom-right corner.  ``cli.py render`` / ``profile`` fill a
``SceneRequest`` and ``RenderSettings`` from their options (shaderkit.cli.render).
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from shaderkit.errors import ShaderkitError, UsageError
from shaderkit.renderer.scene.presets import DEFAULT_PRESET, preset, preset_camera, preset_names
from shaderkit.renderer.scene.settings import OVERLAY_NAMES, RenderSettings

MAX_SIDE = 8192
DEFAULT_SIZE = (1280, 720)
AUSTRIA_PRESET = "grossglockner"
PRESET_ZONES = {"jacksboro": "America/New_York"}  # the original's dates are local (Vienna) time
DEFAULT_ZONE = "Europe/Vienna"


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

    def __post_init__(self):
        if self.dem and self.tiles:
            raise UsageError("give a DEM or height tiles, not both")
        w, h = self.size
        if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
            raise UsageError(f"size {w}x{h}: width and height must be 1..{MAX_SIDE} pixels")


def _source(request: SceneRequest):
    from shaderkit.renderer.terrain.tilesource import open_source

    if request.dem:
        return open_source(request.dem, ortho=request.ortho), False
    if request.tiles:
        return open_source(request.tiles, ortho=request.ortho, cache_dir=request.cache_dir), False
    return open_source(None, ortho=request.ortho), True


def _camera(request: SceneRequest, source, embedded: bool):
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    name = request.preset or (DEFAULT_PRESET if embedded else AUSTRIA_PRESET)
    spec = preset(name)  # UsageError listing the valid presets
    coverage = getattr(source, "coverage", None)
    if coverage is not None:
        x, y, _ = lat_lon_alt_to_world(*spec.point)
        if not (coverage.xmin <= x <= coverage.xmax and coverage.ymin <= y <= coverage.ymax):
            raise UsageError(f"preset {name!r} lies outside the data of {source.name}; "
                             f"choose another with --preset ({', '.join(preset_names())})")
    return name, preset_camera(name, request.size)


def _sun(request: SceneRequest, preset_name: str, camera, log):
    if not request.date:
        return None
    from shaderkit.renderer.scene.sun import parse_time, sun_position

    date = request.date
    when = parse_time(date, None) if re.search(r"(Z|[+-]\d\d:?\d\d)$", date.strip()) \
        else parse_time(date, request.tz or PRESET_ZONES.get(preset_name, DEFAULT_ZONE))
    lat, lon, _ = (float(v) for v in camera.lat_lon_alt())
    pos = sun_position(when, lat, lon)
    log(f"render: sun at {when.isoformat()}: azimuth {float(pos.azimuth):.2f} deg, "
        f"elevation {float(pos.elevation):.2f} deg")
    return tuple(float(v) for v in pos.sun_light_dir())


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
               watch: str | None = None, watch_limit: int = 0,
               log: Callable[[str], None] = _stderr) -> None:
    """Render the scene to ``out``: one image of ``settings.overlay`` (after the URL state) when
    ``overlays`` is None, else each of ``overlays`` (several: a contact sheet).  ``watch``: keep
    re-rendering on every new shader revision from that server or bundle URL (``watch_limit``
    rewrites, 0: until Ctrl+C)."""
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline

    started = time.perf_counter()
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
                  frames: int = 60, warmup: int = 2, log: Callable[[str], None] = _stderr) -> dict:
    """The frame profiler's summary (gpu.profiler) over ``frames`` timed frames of the scene."""
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.profiler import FrameProfiler, profile_frames, profiled_pipeline

    check_frame_counts(frames, warmup)
    source, _, camera, settings = build_scene(settings, request, log=log)
    ctx = create_context()
    profiler = FrameProfiler(ctx)
    pipeline = profiled_pipeline(ctx, source, profiler)
    try:
        profile_frames(pipeline, profiler, camera, settings, frames, warmup)
        if ctx.error != "GL_NO_ERROR":
            raise ShaderkitError(f"GL error after profiling: {ctx.error}")
    finally:
        pipeline.release()
        profiler.release()
        ctx.release()
    return profiler.summary()
