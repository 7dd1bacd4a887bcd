"""``cli.py render``: one PNG of the terrain (or a labelled contact sheet of every overlay).

Without ``--dem`` / ``--tiles`` it renders the embedded DEM (matplotlib's Jacksboro fault)
from its own preset, with no network.  Progress and timings go to stderr; the image gets
the data attribution in its bottom-right corner.
"""

from __future__ import annotations

import argparse
import re
import sys
import time

from shaderkit.errors import ShaderkitError, UsageError
from shaderkit.renderer.scene.presets import DEFAULT_PRESET, preset, preset_camera, preset_names
from shaderkit.renderer.scene.settings import (
    CURTAIN_MODES,
    HEIGHT_LINE_MODES,
    OVERLAY_NAMES,
    OVERLAYS,
    SHADOW_SETUPS,
    SSAO_SETUPS,
    RenderSettings,
    parse_overlay,
)

MAX_SIDE = 8192
DEFAULT_SIZE = (1280, 720)
AUSTRIA_PRESET = "grossglockner"
PRESET_ZONES = {"jacksboro": "America/New_York"}  # the original's dates are local (Vienna) time


def parse_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m:
        raise UsageError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720")
    w, h = int(m[1]), int(m[2])
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise UsageError(f"--size {text}: width and height must be 1..{MAX_SIDE} pixels")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    data = parser.add_mutually_exclusive_group()
    data.add_argument("--dem", metavar="FILE", help="a GeoTIFF (EPSG:4326) or NPZ DEM")
    data.add_argument("--tiles", metavar="DIR_OR_URL",
                      help="height tiles: a folder {z}/{x}/{y}.png, an URL pattern, or 'alpinemaps'")
    parser.add_argument("--ortho", metavar="DIR", help="orthophoto folder {z}/{x}/{y}.jpeg to add")
    parser.add_argument("--cache-dir", metavar="DIR", default=None,
                        help="disk cache for tiles from a server (--tiles URL or alpinemaps)")
    parser.add_argument("--preset", metavar="NAME", default=None,
                        help=f"camera preset ({', '.join(preset_names())}); default: "
                             f"{DEFAULT_PRESET} for the embedded DEM, {AUSTRIA_PRESET} otherwise")
    parser.add_argument("--size", default="x".join(map(str, DEFAULT_SIZE)), metavar="WxH")
    parser.add_argument("--overlay", default="none", metavar="NAME|all",
                        help=f"{', '.join(OVERLAYS)} (or the number), or 'all' for a contact sheet")
    parser.add_argument("--quality", type=float, default=0.5,
                        help="tile detail: permissible screen-space error 1/Q pixels (default 0.5)")
    parser.add_argument("--date", metavar="ISO", help="sun position for this time (default: the "
                        "UBO's fixed light); without an offset it is local time, see --tz")
    parser.add_argument("--tz", default=None, help="zone of --date (default: the preset's region)")
    parser.add_argument("--url", metavar="QUERY", default=None,
                        help="a web-build URL or its query (config, campos, lookat, date, quality); "
                             "overrides the other scene options (renderer/render_url.py)")
    parser.add_argument("--normals", choices=("vertex", "fragment"), default="vertex")
    parser.add_argument("--curtains", choices=tuple(CURTAIN_MODES), default="normal")
    parser.add_argument("--ssao", nargs="?", const="original", default=None, choices=tuple(SSAO_SETUPS),
                        help="screen-space ambient occlusion: original (as bare --ssao), fixed (its bugs "
                             "fixed) or horizon (horizon slices, half resolution: the measured best)")
    parser.add_argument("--shadows", nargs="?", const="original", default=None, choices=tuple(SHADOW_SETUPS),
                        help="cast shadows: original cascaded shadow maps (as bare --shadows), fixed (far, "
                             "horizon and bias fixes, empty cascades skipped) or raymarch (the height tiles)")
    parser.add_argument("--shadow-map-size", type=int, default=2048, metavar="N",
                        help="texels per cascade side (the original: 4096)")
    parser.add_argument("--height-lines", nargs="?", const="original", default="off",
                        choices=tuple(HEIGHT_LINE_MODES),
                        help="contour lines: original (every 100 world-z units, as coded) or true "
                             "(true metres, constant pixel width); bare flag: original")
    parser.add_argument("--height-line-interval", type=float, default=100.0, metavar="M",
                        help="true metres between height lines (--height-lines true)")
    parser.add_argument("--height-line-major", type=int, default=5, metavar="N",
                        help="every N-th height line is major (--height-lines true)")
    parser.add_argument("--flat", action="store_true", help="no Blinn-Phong (the UBO default)")
    parser.add_argument("--attribution", default=None, metavar="TEXT",
                        help="credit line for the elevation data (default: from the source)")
    parser.add_argument("--out", default="terrain.png", metavar="PATH")
    parser.add_argument("--watch", metavar="URL", default=None,
                        help="keep rendering: rewrite --out on every new shader revision from a "
                             "shaderkit server or a static bundle URL (Ctrl+C stops)")
    parser.add_argument("--watch-limit", type=int, default=0, metavar="N",
                        help="with --watch: stop after N rewrites (0: never)")


def _source(args):
    from shaderkit.renderer.terrain.tilesource import open_source

    if args.dem:
        return open_source(args.dem, ortho=args.ortho), False
    if args.tiles:
        return open_source(args.tiles, ortho=args.ortho, cache_dir=args.cache_dir), False
    return open_source(None, ortho=args.ortho), True


def _camera(args, source, embedded: bool, size):
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    name = args.preset or (DEFAULT_PRESET if embedded else AUSTRIA_PRESET)
    spec = preset(name)  # UsageError listing the valid presets
    coverage = getattr(source, "coverage", None)
    if coverage is not None:
        x, y, _ = lat_lon_alt_to_world(*spec.point)
        if not (coverage.xmin <= x <= coverage.xmax and coverage.ymin <= y <= coverage.ymax):
            raise UsageError(f"preset {name!r} lies outside the data of {source.name}; "
                             f"choose another with --preset ({', '.join(preset_names())})")
    return name, preset_camera(name, size)


def _sun(args, preset_name: str, camera):
    if not args.date:
        return None
    from shaderkit.renderer.scene.sun import parse_time, sun_position

    tz = args.tz
    when = parse_time(args.date, None) if re.search(r"(Z|[+-]\d\d:?\d\d)$", args.date.strip()) \
        else parse_time(args.date, tz or PRESET_ZONES.get(preset_name, "Europe/Vienna"))
    lat, lon, _ = (float(v) for v in camera.lat_lon_alt())
    pos = sun_position(when, lat, lon)
    print(f"render: sun at {when.isoformat()}: azimuth {float(pos.azimuth):.2f} deg, "
          f"elevation {float(pos.elevation):.2f} deg", file=sys.stderr)
    return tuple(float(v) for v in pos.sun_light_dir())


def settings_from_args(args) -> RenderSettings:
    effects = {**(SSAO_SETUPS[args.ssao] if args.ssao else {}), **(SHADOW_SETUPS[args.shadows] if args.shadows else {})}
    return RenderSettings(
        normal_mode=0 if args.normals == "fragment" else 1, curtain_mode=CURTAIN_MODES[args.curtains],
        ssao=bool(args.ssao), shadow_map_size=args.shadow_map_size,
        height_lines=HEIGHT_LINE_MODES[args.height_lines], phong=not args.flat, quality=args.quality,
        height_lines_interval=args.height_line_interval, height_lines_major_every=args.height_line_major,
        **effects)


def build_scene(args, with_overlay: bool = True):
    """(source, preset name, camera, settings) from the render options; the overlay applied
    unless ``with_overlay`` is False (a contact sheet applies each itself)."""
    size = parse_size(args.size)
    base = settings_from_args(args)  # checks quality etc. before any GL work
    if with_overlay:
        base = base.for_overlay(parse_overlay(args.overlay))
    source, embedded = _source(args)
    preset_name, camera = _camera(args, source, embedded, size)
    sun = _sun(args, preset_name, camera)
    if sun is not None:
        base = base.replace(sun_light_dir=sun)
    if getattr(args, "url", None):
        from shaderkit.renderer.scene.render_url import apply_url

        zone = args.tz or PRESET_ZONES.get(preset_name, "Europe/Vienna")
        camera, base, notes = apply_url(args.url, camera, base, zone)
        for note in notes:
            print(f"render: --url: {note}", file=sys.stderr)
    return source, preset_name, camera, base


def _render_all(pipeline, ctx, camera, base, overlays):
    images, kinds = [], set()
    for mode in overlays:
        frame = pipeline.render(camera, base.for_overlay(mode))
        images.append(frame.image)
        kinds |= frame.albedo_kinds
        s = frame.stats
        print(f"render: overlay {mode} ({OVERLAY_NAMES[mode]}): {s.tiles} tiles, "
              f"{s.triangles} triangles, {s.total_ms:.0f} ms (driver: link {s.driver_link_ms:.0f} ms, "
              f"first draw {s.driver_first_draw_ms:.0f} ms)", file=sys.stderr)
        if ctx.error != "GL_NO_ERROR":
            raise ShaderkitError(f"GL error after rendering: {ctx.error}")
    return images, kinds


def _write(args, source, overlays, images, kinds) -> None:
    from .contact_sheet import annotate, attribution_lines, contact_sheet, save_png

    credit = [args.attribution] if args.attribution else attribution_lines(source, kinds)
    if len(images) == 1:
        image = annotate(images[0], credit)
    else:
        image = contact_sheet(images, [f"{m} {OVERLAY_NAMES[m]}" for m in overlays], footer=credit)
    try:
        save_png(image, args.out)
    except OSError as err:
        raise ShaderkitError(f"cannot write {args.out}: {err.strerror or err}") from None
    print(f"render: wrote {args.out} ({image.shape[1]}x{image.shape[0]})", file=sys.stderr)


def _watch(args, pipeline, ctx, camera, base, overlays, source) -> None:
    """Re-render on every revision the server publishes; the frame loop never waits on HTTP."""
    from shaderkit.renderer.reload.apply import HotReload
    from shaderkit.renderer.reload.client import ReloadClient

    client = ReloadClient(args.watch, targets=(pipeline.cache.target,), name="render --watch").start()
    hot, rewrites = HotReload(client, pipeline.cache), 0
    print(f"render: watching {args.watch} (Ctrl+C stops)", file=sys.stderr)
    try:
        while not args.watch_limit or rewrites < args.watch_limit:
            report = hot.frame_boundary()
            if report is None or not report.swapped:
                time.sleep(0.02)
                continue
            print(f"render: revision {hot.revision.number}: {len(report.swapped)} program(s) swapped, "
                  f"{len(report.failed)} kept their last good version", file=sys.stderr)
            images, kinds = _render_all(pipeline, ctx, camera, base, overlays)
            _write(args, source, overlays, images, kinds)
            rewrites += 1
    except KeyboardInterrupt:
        pass
    finally:
        client.stop()


def run(args) -> int:
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline

    size = parse_size(args.size)
    overlays = list(OVERLAY_NAMES) if args.overlay == "all" else [parse_overlay(args.overlay)]
    started = time.perf_counter()
    source, preset_name, camera, base = build_scene(args, with_overlay=False)
    if args.url and args.overlay == "none":
        overlays = [base.overlay]  # the URL's config chose it
    print(f"render: {source.name}, preset {preset_name}, {size[0]}x{size[1]}, "
          f"{len(overlays)} overlay(s)", file=sys.stderr)
    ctx = create_context()
    pipeline = Pipeline(ctx, source)
    try:
        images, kinds = _render_all(pipeline, ctx, camera, base, overlays)
        _write(args, source, overlays, images, kinds)
        print(f"render: done in {time.perf_counter() - started:.1f} s", file=sys.stderr)
        if args.watch:
            _watch(args, pipeline, ctx, camera, base, overlays, source)
    finally:
        pipeline.release()
        ctx.release()
    return 0


def cli_main(args=None) -> int:
    """Runs ``render`` from a parsed Namespace (cli.py) or an argv list (standalone)."""
    if not isinstance(args, argparse.Namespace):
        parser = argparse.ArgumentParser(prog="shaderkit render", description=__doc__.split("\n")[0])
        add_arguments(parser)
        args = parser.parse_args(args)
    try:
        return run(args)
    except ShaderkitError as err:
        print(f"shaderkit render: error: {err}", file=sys.stderr)
        return err.exit_code


if __name__ == "__main__":
    sys.exit(cli_main())
