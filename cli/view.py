"""``cli.py view``: the desktop viewer, with the render options (``cli.render.add_arguments``).

Imported only for this command (glfw, numpy, the renderer).
"""

from __future__ import annotations

import argparse

from shaderkit.errors import UsageError

from .common import run_command
from .render import add_arguments as add_render_arguments
from .render import parse_size, request_from_args, settings_from_args

VIEW_DOC = ("The desktop viewer: a window running render's pipeline; mouse orbit/pan/zoom, WASD, "
            "presets on 1..9, F5 reload, F6 loop, F8 stats, H HUD, O/Shift+O overlay, P screenshot, "
            "U URL state, Tab panel, Esc quit.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_render_arguments(parser)
    for action in parser._actions:   # render's options, re-read for a window
        if "--watch" in action.option_strings:
            action.help = ("reload shaders from a running `serve` (or a static bundle URL) instead "
                           "of watching the shader files on disk")
        elif {"--out", "--watch-limit", "--mkdir"} & set(action.option_strings):
            action.help, action.default = argparse.SUPPRESS, None   # a PNG per frame does not apply
    parser.add_argument("--shaders", metavar="DIR", default=None,
                        help="shader folder with programs.toml to compile and watch (default: "
                             "./shaders if it has one, else the shipped shaders)")
    parser.add_argument("--no-watch", action="store_true", help="do not watch the shader files")
    parser.add_argument("--frames", type=int, default=None, metavar="N",
                        help="draw N frames, then quit (with --screenshot: the last one as PNG)")
    parser.add_argument("--screenshot", metavar="PATH", default=None,
                        help="on quitting, save the last frame as shown (text included) as PNG")
    parser.add_argument("--script", metavar="FILE", default=None,
                        help="timed input: a JSON list of {frame|time, key|drag+button|scroll|click[, at]} "
                             "(README: Desktop viewer)")
    parser.add_argument("--quit-after", type=float, default=None, metavar="S",
                        help="quit after S seconds")
    parser.add_argument("--report", metavar="FILE", default=None,
                        help="on quitting, write JSON: frames, their times, reloads, compiles, errors")
    parser.add_argument("--on-demand", action="store_true",
                        help="start with the render loop on demand (F6): no frame while nothing changes")
    parser.add_argument("--no-hud", action="store_true", help="start with the HUD hidden (H)")
    parser.add_argument("--panel", action="store_true", help="start with the parameter panel (imgui) open (Tab)")
    parser.add_argument("--stats", action="store_true", help="start with the statistics shown (F8)")
    parser.add_argument("--screenshot-dir", metavar="DIR", default=".",
                        help="where P saves view-NNN.png (default: the current folder)")


def run_view(args) -> int:
    from shaderkit.renderer.viewer.app import KEY_NAMES, ViewerOptions, view
    from shaderkit.renderer.viewer.script import load_script

    if args.out is not None:
        raise UsageError("view has no --out: use --screenshot PATH (or P in the window)")
    if args.overlay == "all":
        raise UsageError("view shows one overlay at a time (O / Shift+O cycle them): give --overlay NAME")
    size = parse_size(args.size)
    script = load_script(args.script, KEY_NAMES) if args.script else []
    from shaderkit.renderer.scene.settings import parse_overlay

    overlay = parse_overlay(args.overlay)
    if args.url and args.overlay == "none":
        overlay = None  # the URL's config chooses it, as for render
    from shaderkit.resources import default_shader_root
    root = args.shaders if args.shaders is not None else str(default_shader_root())
    options = ViewerOptions(
        size=size, frames=args.frames, screenshot=args.screenshot, script=script,
        overlay=overlay, quit_after=args.quit_after, report=args.report, shader_root=root, watch_url=args.watch,
        watch_files=not args.no_watch, continuous=not args.on_demand, hud=not args.no_hud,
        panel=args.panel, stats=args.stats, screenshot_dir=args.screenshot_dir,
        effects={group: (None if name in (None, "off") else name) for group, name in
                 (("ssao", args.ssao), ("shadows", args.shadows), ("height_lines", args.height_lines))})
    return view(settings_from_args(args), request_from_args(args, size), options)


def main(argv=None) -> int:
    """``cli.py view [render options] [--frames N] [--screenshot PATH] [--script FILE] ...``."""
    return run_command("view", VIEW_DOC, add_arguments, run_view, argv)
