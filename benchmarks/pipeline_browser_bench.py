"""``cli.py bench pipeline --browser``: the report's figures 2-4 on a second machine, Chromium's
SwiftShader (ANGLE, through /view), next to Mesa llvmpipe (``Pipeline.render``) in this process.

Both are CPU rasterisers: the figures are ratios within each (forward / deferred, stage shares),
and SwiftShader against llvmpipe for the same frame, not GPU claims.

Per view (the original's presets grossglockner and karwendel on the Austria DEM: the page serves
one DEM, so the embedded DEM's jacksboro is left to ``bench pipeline``) and ``--size``: one
``cli.py serve --variants used --dem`` (the sets' reach: the FORWARD_SHADING variants among
them), one /view page at that viewport, the same camera as a URL query for both and the UBO's
fixed light (no ``date``).  Configurations forward / deferred x flat (phong off, the atmosphere
on, as the report's "without shading") / phong: the page switches with
``shaderkitView.setPipeline`` / ``setPhong`` (programs compiled once, kept by hash) and times
``timeStages(1)``: each stage ended by a 1-pixel read-back of its target (render.js ``mark``),
the frame by a canvas read-back (Chromium's ``finish()`` returns early).  llvmpipe: the same
settings, ``profile=True`` (each stage ``finish()``ed), its atmosphere / background / geometry /
compose stages summed as the page's draw.  Round robin over the configurations with a rotating
start, both renderers in each round, one warm-up frame each; medians with [min, max].
Fig 3: deferred + phong with the original's SSAO and cascades and the best named sets
(``shaderkitView.setEffects``; the sun at DATE, low enough for shadows to show; cascades of
SHADOW_MAP_SIZE^2 on both, the page's default, not the renderer's 4096^2).
Pixel check: the page's forward and deferred frames (max and mean difference in 8-bit steps).
Results: benchmarks/results/pipeline_browser.json, benchmarks/pipeline_browser_fig2.png.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import re
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import note, save_results, stage, steps, tick
from benchmarks.browser_bench import (
    CHROMIUM_FLAGS,
    DEFAULT_DEM,
    REPO,
    Server,
    _preset_query,
    _ready,
    _render_setup,
)

# label -> (forward, phong, ssao set, shadow set)
CONFIGS = {"forward flat": (True, False, None, None), "deferred flat": (False, False, None, None),
           "forward phong": (True, True, None, None), "deferred phong": (False, True, None, None),
           "ssao original": (False, True, "original", None), "shadows original": (False, True, None, "original"),
           "ssao+shadows original": (False, True, "original", "original"),
           "ssao horizon": (False, True, "horizon", None), "shadows raymarch": (False, True, None, "raymarch"),
           "horizon+raymarch": (False, True, "horizon", "raymarch")}
FIG3 = ("deferred phong", "ssao original", "shadows original", "ssao+shadows original", "ssao horizon",
        "shadows raymarch", "horizon+raymarch")
SHADOW_MAP_SIZE = 2048   # the page's default (#shadowmap); the renderer's set to the same
DATE = "2024-12-21T15:00"  # a low sun (9.5 degrees at grossglockner): shadows show, as test_view_effects'

PRESETS = ("grossglockner", "karwendel")
RENDER_DRAW = ("atmosphere", "background", "shadows", "geometry", "ssao", "compose")   # pipeline.py's stages of a draw


def _med(values) -> dict:
    return {"ms": round(statistics.median(values), 2), "range": [round(min(values), 2), round(max(values), 2)]}


async def _switch(page, forward: bool, phong: bool, ssao, shadows) -> None:
    got = await page.evaluate(
        "async ([f, p, a, s]) => { const v = window.shaderkitView; await v.setEffects(a, s);"
        " return [await v.setPipeline(f ? 'forward' : 'deferred'), await v.setPhong(p),"
        " v.axes.SSAO_ENABLED || 0, (v.axes.CSM_ENABLED || 0) + 2 * (v.axes.SHADOW_RAYMARCH || 0)]; }",
        [forward, phong, ssao, shadows])
    want = [int(forward), int(phong), int(ssao is not None), {None: 0, "raymarch": 2}.get(shadows, 1)]
    if got != want:
        raise SystemExit(f"shaderkit bench pipeline --browser: the page draws {got}, asked for {want} "
                         f"(forward, phong, ssao, shadows; is the server's selection `used`?)")


def _settings(base, forward: bool, phong: bool, ssao, shadows):
    from shaderkit.renderer.scene.settings import set_fields

    fields = {**(set_fields("ssao", ssao) if ssao else {}), **(set_fields("shadows", shadows) if shadows else {})}
    return base.replace(forward=forward, phong=phong, shadow_map_size=SHADOW_MAP_SIZE, **fields)


async def _heightmap_builds(page, pipeline, camera, settings) -> dict:
    """The ray-marched heightmap's build, on each renderer's CPU: both cache it per camera, so the
    timed frames (one unmoving view) draw it cached; a moving camera builds it every frame."""
    await _switch(page, False, True, None, "raymarch")
    page_ms = await page.evaluate("() => { const v = window.shaderkitView; v.timeStages(1);"
                                  " return v.effects().heightmap.buildMs; }")
    frame = pipeline.render(camera, settings)
    tiles = [pipeline.source.fetch(t) for t in frame.tiles]
    t0 = time.perf_counter()
    pipeline.heightmap.build_grid(tiles, camera.position, settings.heightmap_size)
    return {"swiftshader": round(page_ms, 1), "llvmpipe": round((time.perf_counter() - t0) * 1e3, 1),
            "size": settings.heightmap_size}


def _dated_query(preset: str, size) -> str:
    """The preset's camera as the original's URL query, with ``date`` DATE (Europe/Vienna)."""
    import dataclasses
    from datetime import datetime

    from shaderkit.renderer.scene.urlstate import decode_query, encode_query

    state = decode_query(_preset_query(preset, size))
    return encode_query(dataclasses.replace(state, date=datetime.fromisoformat(DATE)))


async def _picture(page) -> np.ndarray:
    from PIL import Image

    await page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    return np.asarray(Image.open(io.BytesIO(await page.locator("#view").screenshot())).convert("RGB"), dtype=np.int16)


async def bench_view(page, url: str, dem: Path, preset: str, size, reps: int) -> dict:
    query = _dated_query(preset, size)
    await page.goto(url + "/view?" + query + "#client=bench-pipeline")
    await _ready(page)
    ctx, pipeline, camera, base = _render_setup(dem, preset, size, query)
    page_runs = {label: [] for label in CONFIGS}
    render_runs = {label: [] for label in CONFIGS}
    pictures = {}
    try:
        labels = list(CONFIGS)
        for rep in range(reps + 1):                           # round 0: the warm-up frames
            for label in labels[rep % len(labels):] + labels[:rep % len(labels)]:
                config = CONFIGS[label]
                await _switch(page, *config)
                if rep == 0 and label in ("forward phong", "deferred phong"):
                    pictures[label] = await _picture(page)
                timed = (await page.evaluate("() => window.shaderkitView.timeStages(1)"))[0]
                stats = pipeline.render(camera, _settings(base, *config)).stats
                if rep:
                    page_runs[label].append(timed)
                    render_runs[label].append(stats)
                tick()
        tiles = await page.evaluate("() => window.shaderkitView.tiles")
        render_tiles = stats.tiles
        render_driver = ctx.info["GL_RENDERER"]
        heightmap = await _heightmap_builds(page, pipeline, camera, _settings(base, *CONFIGS["shadows raymarch"]))
    finally:
        pipeline.release()
        ctx.release()
    out = {"view": f"{preset} {size[0]}x{size[1]}", "preset": preset, "size": list(size),
           "tiles": {"page": tiles, "render": render_tiles}, "render_driver": render_driver,
           "heightmap_build_ms": heightmap, "configs": {}}
    for label in CONFIGS:
        pr, rr = page_runs[label], render_runs[label]
        stage_names = list(pr[0]["stages"])
        out["configs"][label] = {
            "swiftshader": {"draw": _med([r["total"] for r in pr]),
                            "stages": {n: _med([r["stages"][n] for r in pr]) for n in stage_names}},
            "llvmpipe": {"draw": _med([sum(s.stages_ms.get(k, 0.0) for k in RENDER_DRAW) for s in rr]),
                         "frame": _med([s.total_ms for s in rr]),
                         "stages": {n: _med([s.stages_ms[n] for s in rr]) for n in RENDER_DRAW if n in rr[0].stages_ms}}}
    for renderer in ("swiftshader", "llvmpipe"):
        c = out["configs"]
        out.setdefault("gain", {})[renderer] = {
            shading: round(c[f"forward {shading}"][renderer]["draw"]["ms"] / c[f"deferred {shading}"][renderer]["draw"]["ms"], 3)
            for shading in ("flat", "phong")}
    page = out["configs"]   # the page's forward frame blits onto the canvas; the renderer's reads back
    out["gain_without_present"] = {shading: round(
        (page[f"forward {shading}"]["swiftshader"]["draw"]["ms"] - page[f"forward {shading}"]["swiftshader"]["stages"]["present"]["ms"])
        / page[f"deferred {shading}"]["swiftshader"]["draw"]["ms"], 3) for shading in ("flat", "phong")}
    out["fig3_cost"] = {renderer: {label: round(page[label][renderer]["draw"]["ms"] / page["deferred phong"][renderer]["draw"]["ms"] - 1, 3)
                                   for label in FIG3} for renderer in ("swiftshader", "llvmpipe")}
    out["swiftshader_over_llvmpipe"] = {label: round(c["swiftshader"]["draw"]["ms"] / c["llvmpipe"]["draw"]["ms"], 2)
                                        for label, c in out["configs"].items()}
    diff = np.abs(pictures["forward phong"] - pictures["deferred phong"]).max(axis=2)
    out["forward_vs_deferred_page"] = {"max_steps": int(diff.max()), "mean_steps": round(float(diff.mean()), 3)}
    return out


async def _run(args, url: str, results: dict) -> None:
    from playwright.async_api import async_playwright

    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.size]
    views = [(p, s) for s in sizes for p in args.presets]
    with steps("pipeline --browser", len(views) * len(CONFIGS) * (args.reps + 1)), \
            tempfile.TemporaryDirectory(prefix="shaderkit-chromium-") as profile:
        async with async_playwright() as pw:
            for preset, size in views:
                stage(f"{preset} {size[0]}x{size[1]}")
                context = await pw.chromium.launch_persistent_context(
                    profile, executable_path=args.chromium, headless=True, args=CHROMIUM_FLAGS,
                    viewport={"width": size[0], "height": size[1]}, device_scale_factor=1)
                try:
                    page = context.pages[0] if context.pages else await context.new_page()
                    run = await bench_view(page, url, args.dem, preset, size, args.reps)
                    if not results.get("page_driver"):
                        results["page_driver"] = await page.evaluate("() => window.shaderkitView.driver")
                    results["runs"].append(run)
                finally:
                    await context.close()


def print_tables(results: dict) -> None:
    p = print
    p(f"bench pipeline --browser: {results['page_driver'].get('renderer')} (page) and {results['runs'][0]['render_driver']}"
      f" (render), {results['reps']} interleaved frames per configuration, {results['seconds']:.0f} s")
    p("\nfig 2  forward vs deferred, effects off: draw ms, median [min-max]; gain = forward / deferred")
    p(f"{'view':<24}{'shading':<8}{'renderer':<13}{'forward ms':>22}{'deferred ms':>22}{'gain':>8}"
      f"{'w/o blit':>10}")
    for run in results["runs"]:
        for shading in ("flat", "phong"):
            for renderer in ("swiftshader", "llvmpipe"):
                f = run["configs"][f"forward {shading}"][renderer]["draw"]
                d = run["configs"][f"deferred {shading}"][renderer]["draw"]
                blit = f"{run['gain_without_present'][shading]:10.3f}" if renderer == "swiftshader" else ""
                p(f"{run['view']:<24}{shading:<8}{renderer:<13}{_fmt(f):>22}{_fmt(d):>22}"
                  f"{run['gain'][renderer][shading]:8.3f}{blit}")
    p(f"\nfig 3  effects, deferred + phong, sun at {DATE}, {SHADOW_MAP_SIZE}^2 cascades: draw ms (cost = draw / no effects - 1)")
    p(f"{'view':<24}{'renderer':<13}" + "".join(f"{lab[:20]:>22}" for lab in FIG3))
    for run in results["runs"]:
        for renderer in ("swiftshader", "llvmpipe"):
            p(f"{run['view']:<24}{renderer:<13}" + "".join(
                f"{run['configs'][lab][renderer]['draw']['ms']:>12.1f} ({run['fig3_cost'][renderer][lab]:+6.0%})" for lab in FIG3))
    p("  the raymarch rows draw a cached heightmap (one unmoving view); a moving camera builds it every"
      " frame: " + "; ".join(f"{run['view']} {run['heightmap_build_ms']['swiftshader']:.0f} ms (page) /"
                             f" {run['heightmap_build_ms']['llvmpipe']:.0f} ms (render), {run['heightmap_build_ms']['size']}^2"
                             for run in results["runs"]))
    p("\nfig 4  per stage, phong, median ms (share of the draw)")
    for run in results["runs"]:
        for label in ("deferred phong", "forward phong", "ssao+shadows original", "horizon+raymarch"):
            for renderer in ("swiftshader", "llvmpipe"):
                c = run["configs"][label][renderer]
                total = sum(v["ms"] for v in c["stages"].values()) or 1.0
                p(f"  {run['view']:<22}{label:<24}{renderer:<13}" + "  ".join(
                    f"{n} {v['ms']:.1f} ({v['ms'] / total:.0%})" for n, v in c["stages"].items()))
    p("\nSwiftShader / llvmpipe, draw time: " + "; ".join(
        f"{run['view']}: " + ", ".join(f"{k} {v:.2f}" for k, v in run["swiftshader_over_llvmpipe"].items())
        for run in results["runs"]))
    p("page forward vs deferred picture: " + "; ".join(
        f"{run['view']}: max {run['forward_vs_deferred_page']['max_steps']} steps, mean "
        f"{run['forward_vs_deferred_page']['mean_steps']}" for run in results["runs"]))


def _fmt(m: dict) -> str:
    return f"{m['ms']:.1f} [{m['range'][0]:.1f}-{m['range'][1]:.1f}]"


def plot(results: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results["runs"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = np.arange(len(runs))
    for i, (renderer, shading) in enumerate((("swiftshader", "flat"), ("swiftshader", "phong"),
                                             ("llvmpipe", "flat"), ("llvmpipe", "phong"))):
        ax.bar(x + (i - 1.5) * 0.2, [r["gain"][renderer][shading] for r in runs], 0.2, label=f"{renderer}, {shading}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, [r["view"].replace(" ", "\n") for r in runs])
    ax.set_ylabel("forward / deferred draw time")
    ax.set_title("fig 2 on two CPU rasterisers: > 1 means deferred is faster")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cli.py bench pipeline --browser", description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=5, help="timed frames per configuration and renderer (default 5)")
    parser.add_argument("--size", action="append", help="viewport WxH (repeatable; default 640x360)")
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    parser.add_argument("--dem", type=Path, default=DEFAULT_DEM, help=f"the DEM to serve (default {DEFAULT_DEM})")
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    parser.add_argument("--no-plots", action="store_true", help="write no PNG")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    args.size = args.size or ["640x360"]
    if any(not re.fullmatch(r"\d+x\d+", s.lower()) for s in args.size):
        parser.error(f"--size {args.size}: want WxH")
    if args.reps < 1:
        parser.error("--reps must be at least 1")
    if not args.dem.exists():
        raise SystemExit(f"shaderkit bench pipeline --browser: no DEM at {args.dem} (--dem FILE)")
    if not (args.chromium and os.access(args.chromium, os.X_OK)):
        raise SystemExit("shaderkit bench pipeline --browser: chromium not found (apt-get install chromium; --chromium PATH)")
    os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")
    results: dict = {"reps": args.reps, "cpus": os.cpu_count(), "runs": [],
                     "note": "no GPU machine: SwiftShader (page) and llvmpipe (render), both CPU rasterisers"}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="shaderkit-pipeline-browser-") as tmp:
        root = Path(tmp) / "shaders"
        shutil.copytree(REPO / "shaders", root, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
        server = Server(root, args.dem, Path(tmp) / "serve.log", variants="used")
        try:
            asyncio.run(_run(args, server.url, results))
        finally:
            server.stop()
    results["seconds"] = time.perf_counter() - started
    if not args.no_plots:
        results["plot"] = str(plot(results, REPO / "benchmarks" / "pipeline_browser_fig2.png").relative_to(REPO))
    save_results("pipeline_browser", results)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print_tables(results)
    note(f"results: {results.get('plot', '')} benchmarks/results/pipeline_browser.json")
    return 0
