"""``cli.py render`` and ``cli.py profile``: their options -> SceneRequest + RenderSettings.

Imported only for these commands (numpy, the renderer), so the others start without them.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

from shaderkit.errors import ShaderkitError, UsageError
from shaderkit.renderer.render import (
    AUSTRIA_PRESET,
    DEFAULT_SIZE,
    DEFAULT_SUN_ALGORITHM,
    MAX_SIDE,
    SUN_ALGORITHMS,
    SceneRequest,
    check_frame_counts,
    check_output,
    profile_scene,
    render_png,
)
from shaderkit.renderer.scene.presets import DEFAULT_PRESET, REGIONS, presets_help
from shaderkit.renderer.scene.settings import (
    CURTAIN_MODES,
    OVERLAY_NAMES,
    OVERLAYS,
    RenderSettings,
    parse_overlay,
    set_fields,
    set_names,
)

from .common import run_command

RENDER_DOC = "``cli.py render``: one PNG of the terrain (or a labelled contact sheet of every overlay)."
PROFILE_DOC = ("Frame profiler: the original's timers (TimerManager) over our pipeline, "
               "and ``cli.py profile``.")


def parse_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m:
        raise UsageError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720")
    w, h = int(m[1]), int(m[2])
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise UsageError(f"--size {text}: width and height must be 1..{MAX_SIDE} pixels")
    return w, h


def _dates_help() -> str:
    return "; ".join(f"{r.title}: {r.default_date} {r.zone}" for r in REGIONS.values())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    data = parser.add_mutually_exclusive_group()
    data.add_argument("--dem", metavar="FILE",
                      help="a DEM: GeoTIFF / COG / any raster GDAL reads, in any CRS (reprojected to Web "
                           "Mercator tiles, bilinear), or an NPZ with a 'crs' key; default: the embedded DEM")
    data.add_argument("--tiles", metavar="DIR_OR_URL",
                      help="height tiles: a folder {z}/{x}/{y}.png, an URL pattern, or 'alpinemaps'")
    parser.add_argument("--ortho", metavar="DIR", help="orthophoto folder {z}/{x}/{y}.jpeg to add")
    parser.add_argument("--cache-dir", metavar="DIR", default=None,
                        help="disk cache for tiles from a server (--tiles URL or alpinemaps)")
    parser.add_argument("--preset", metavar="NAME", default=None,
                        help=f"camera preset, by region: {presets_help()}. Default: "
                             f"{DEFAULT_PRESET} for the embedded DEM, {AUSTRIA_PRESET} otherwise")
    parser.add_argument("--size", default="x".join(map(str, DEFAULT_SIZE)), metavar="WxH", help="image size")
    parser.add_argument("--overlay", default="none", metavar="NAME|all",
                        help=f"{', '.join(OVERLAYS)} (or the number), or 'all' for a contact sheet")
    parser.add_argument("--quality", type=float, default=0.5,
                        help="tile detail: permissible screen-space error 1/Q pixels (default 0.5)")
    parser.add_argument("--date", metavar="ISO", help="sun position for this time; without an offset it "
                        f"is local time, see --tz. Default: the preset's region's time ({_dates_help()}), "
                        "a low sun whose shadows --shadows shows")
    parser.add_argument("--sun-algorithm", choices=SUN_ALGORITHMS, default=DEFAULT_SUN_ALGORITHM,
                        help="spa: NREL SPA; suncalc: the original's port (reproduces its pictures)")
    parser.add_argument("--fixed-light", action="store_true",
                        help="the UBO's fixed light (normalize(1,-1,-1)) instead of a sun time "
                             "(the original without a date)")
    parser.add_argument("--tz", default=None, help="zone of --date (default: the preset's region)")
    parser.add_argument("--url", metavar="QUERY", default=None,
                        help="a web-build URL or its query (config, campos, lookat, date, quality); "
                             "overrides the other scene options (renderer/scene/render_url.py)")
    parser.add_argument("--normals", choices=("vertex", "fragment"), default="vertex",
                        help="normal mode: per vertex (finite differences, the original's) or per fragment")
    parser.add_argument("--curtains", choices=tuple(CURTAIN_MODES), default="normal",
                        help="tile skirts hiding cracks")
    parser.add_argument("--ssao", nargs="?", const="original", default=None, choices=set_names("ssao"),
                        help="screen-space ambient occlusion: original (as bare --ssao), fixed (its bugs "
                             "fixed) or horizon (horizon slices, half resolution: the measured best)")
    parser.add_argument("--shadows", nargs="?", const="original", default=None, choices=set_names("shadows"),
                        help="cast shadows: original cascaded shadow maps (as bare --shadows), fixed (far, "
                             "horizon and bias fixes, empty cascades skipped) or raymarch (the height tiles)")
    parser.add_argument("--shadow-map-size", type=int, default=2048, metavar="N",
                        help="texels per cascade side (the original: 4096)")
    parser.add_argument("--height-lines", nargs="?", const="original", default="off",
                        choices=("off",) + set_names("height_lines"),
                        help="contour lines: original (every 100 world-z units, as coded) or true "
                             "(true metres, constant pixel width); bare flag: original")
    parser.add_argument("--height-line-interval", type=float, default=100.0, metavar="M",
                        help="true metres between height lines (--height-lines true)")
    parser.add_argument("--height-line-major", type=int, default=5, metavar="N",
                        help="every N-th height line is major (--height-lines true)")
    parser.add_argument("--flat", action="store_true", help="no Blinn-Phong (the UBO default)")
    parser.add_argument("--attribution", default=None, metavar="TEXT",
                        help="credit line for the elevation data (default: from the source)")
    parser.add_argument("--out", default="terrain.png", metavar="PATH",
                        help="the PNG to write; its folder must exist (or --mkdir)")
    parser.add_argument("--mkdir", action="store_true", help="create --out's folder when it is missing")
    parser.add_argument("--watch", metavar="URL", default=None,
                        help="keep rendering: rewrite --out on every new shader revision from a "
                             "shaderkit server or a static bundle URL (Ctrl+C stops)")
    parser.add_argument("--watch-limit", type=int, default=0, metavar="N",
                        help="with --watch: stop after N rewrites (0: never)")


def add_profile_arguments(parser: argparse.ArgumentParser) -> None:
    add_arguments(parser)
    parser.add_argument("--frames", type=int, default=60, metavar="N", help="timed frames (1..10000)")
    parser.add_argument("--warmup", type=int, default=2, metavar="N",
                        help="untimed frames first (compiles, uploads; on llvmpipe one was not enough)")
    parser.add_argument("--json", action="store_true", help="print the timers as JSON")
    parser.set_defaults(out="profile.png")


def settings_from_args(args) -> RenderSettings:
    """The named effects are the manifest's variant sets (shaders/programs.toml [sets])."""
    effects = {}
    for group, name in (("ssao", args.ssao), ("shadows", args.shadows), ("height_lines", args.height_lines)):
        if name not in (None, "off"):
            effects.update(set_fields(group, name))
    return RenderSettings(
        normal_mode=0 if args.normals == "fragment" else 1, curtain_mode=CURTAIN_MODES[args.curtains],
        shadow_map_size=args.shadow_map_size, phong=not args.flat, quality=args.quality,
        height_lines_interval=args.height_line_interval, height_lines_major_every=args.height_line_major,
        **effects)


def request_from_args(args, size: tuple[int, int]) -> SceneRequest:
    return SceneRequest(dem=args.dem, tiles=args.tiles, ortho=args.ortho, cache_dir=args.cache_dir,
                        preset=args.preset, size=size, date=args.date, tz=args.tz, url=args.url,
                        sun_algorithm=getattr(args, "sun_algorithm", DEFAULT_SUN_ALGORITHM),
                        fixed_light=getattr(args, "fixed_light", False))


def run_render(args) -> int:
    size = parse_size(args.size)  # the checks in the order the options are read
    overlays = list(OVERLAY_NAMES) if args.overlay == "all" else [parse_overlay(args.overlay)]
    if args.url and args.overlay == "none":
        overlays = None  # the URL's config chooses it
    settings = settings_from_args(args)
    check_output(args.out, mkdir=args.mkdir)  # before any data is opened
    render_png(settings, request_from_args(args, size), args.out, overlays=overlays,
               attribution=args.attribution, watch=args.watch, watch_limit=args.watch_limit,
               mkdir=args.mkdir)
    return 0


def run_profile(args) -> int:
    from shaderkit.renderer.gpu.profiler import format_table, write_chart

    check_frame_counts(args.frames, args.warmup)
    if args.overlay == "all":
        raise UsageError("profile renders one overlay: give --overlay NAME")
    request = request_from_args(args, parse_size(args.size))
    check_output(args.out, mkdir=args.mkdir)
    settings = settings_from_args(args).for_overlay(parse_overlay(args.overlay))
    from shaderkit.progress import Progress

    with Progress(args.frames + args.warmup, "profile", "frame") as bar:
        summary = profile_scene(settings, request, frames=args.frames, warmup=args.warmup, tick=bar.update)
    try:
        write_chart(summary, args.out)
    except OSError as err:
        raise ShaderkitError(f"cannot write {args.out}: {err.strerror or err}") from None
    print(json.dumps(summary, indent=2) if args.json else format_table(summary))
    print(f"profile: wrote {args.out}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    """``cli.py render [options]``."""
    return run_command("render", RENDER_DOC, add_arguments, run_render, argv)


def profile_main(argv=None) -> int:
    """``cli.py profile [render options] [--frames N] [--warmup N] [--json]``."""
    return run_command("profile", PROFILE_DOC, add_profile_arguments, run_profile, argv)
