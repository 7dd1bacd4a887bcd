"""Pipeline benchmark: the seed report's chapter 3 measurements (figures 2-4), reproduced on
this machine, and a test of its explanation (overdraw x atmosphere).

Per view (the original's presets on the Austria DEM when ../shared/data is there:
grossglockner, karwendel; and the embedded DEM's jacksboro) and size (640x360, 1280x720), one
process renders every configuration round robin with a rotating start (drift and background
load favour none), one warm-up frame each, then ``--reps`` timed frames; CPU time around
``ctx.finish()`` per stage (``Pipeline(profile=True)``: GPU timer queries mean nothing on
llvmpipe), medians with [min, max]:

fig 2  forward vs deferred, effects off, shading off (flat: phong off; the atmosphere stays on,
       as in the report) and on (Blinn-Phong): frame ms, deferred gain = forward / deferred.
fig 3  the frame-time cost of SSAO, shadows and both, for the original's setups (sets
       ssao.original, shadows.original: 32-sample kernel, 4 x 4096^2 cascades) and the best
       named sets (ssao.horizon, shadows.raymarch), deferred with phong on.
fig 4  the per-stage split, as the profiler's timers name the stages (FrameProfiler on
       llvmpipe: atmosphere, shadowmap, tiles, ssao, compose; forward adds "background").
overdraw  fragments rasterised by the tile geometry (occlusion query, depth test off), fragments
       passing the depth test in the drawing order (depth on: what a forward frame shades with
       early depth testing) front to back and in a random order, and the terrain pixels; the
       overdraw factor is passed / terrain pixels.  Atmosphere share: the same frames with the
       terrain atmosphere compiled out (TERRAIN_SHADING_ATMOSPHERE 0, ad hoc programs) give its
       cost in compose (deferred) and in the tile stage (forward); a forward frame drawn in a
       random order says whether llvmpipe's cost follows the depth-passing fragments.

``--quick``: 640x360 and the first view only.  Results: benchmarks/results/pipeline.json and
benchmarks/pipeline_fig{2,3,4}.png, pipeline_overdraw.png.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import interleaved_frames, note, save_results, stage, steps, tick

ROOT = Path(__file__).resolve().parent.parent
AUSTRIA_DEM = ROOT.parent / "shared" / "data" / "austria_dem_wgs84.tif"
PLOTS = Path(__file__).resolve().parent
SIZES = ((640, 360), (1280, 720))

FIG2 = ("forward flat", "deferred flat", "forward phong", "deferred phong")
FIG3 = ("deferred phong", "ssao original", "shadows original", "ssao+shadows original",
        "ssao horizon", "shadows raymarch", "horizon+raymarch")
EXTRA = ("deferred phong, no atmosphere", "forward phong, no atmosphere", "forward phong, random order")
STAGE_ORDER = ("atmosphere", "shadowmap", "background", "tiles", "ssao", "compose")


def _scenes():
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    out = []
    if AUSTRIA_DEM.exists():
        from shaderkit.renderer.terrain.dem import read_geotiff

        source = DemTileSource(read_geotiff(AUSTRIA_DEM))
        out += [("grossglockner", source), ("karwendel", source)]
    from shaderkit.renderer.errors import EmbeddedDemUnavailableError
    from shaderkit.renderer.terrain.dem import load_jacksboro

    try:
        out.append(("jacksboro", DemTileSource(load_jacksboro())))
    except EmbeddedDemUnavailableError as err:  # ships with matplotlib; absent: Austria only
        note(f"bench pipeline: embedded DEM unavailable ({err})")
    return out


def configurations():
    """label -> (settings, {program: override}); overrides are filled in per pipeline."""
    from shaderkit.renderer.scene.settings import RenderSettings, set_fields

    base = RenderSettings()
    flat = base.replace(phong=False)
    so, sh = set_fields("ssao", "original"), set_fields("shadows", "original")
    hz, rm = set_fields("ssao", "horizon"), set_fields("shadows", "raymarch")
    return {
        "forward flat": flat.replace(forward=True), "deferred flat": flat,
        "forward phong": base.replace(forward=True), "deferred phong": base,
        "ssao original": base.replace(**so), "shadows original": base.replace(**sh),
        "ssao+shadows original": base.replace(**so, **sh),
        "ssao horizon": base.replace(**hz), "shadows raymarch": base.replace(**rm),
        "horizon+raymarch": base.replace(**hz, **rm),
        "deferred phong, no atmosphere": base, "forward phong, no atmosphere": base.replace(forward=True),
        "forward phong, random order": base.replace(forward=True, sort="off"),
    }


def _no_atmosphere(pipeline, program: str, settings) -> object:
    """The frame's own variant of ``program`` with TERRAIN_SHADING_ATMOSPHERE 0, compiled ad hoc."""
    from shaderkit.preprocess import Preprocessor
    from shaderkit.resources import bundled_manifest

    manifest = pipeline.cache.manifest
    spec = manifest.programs[program]
    values = manifest.scenes.normalize(settings.axis_values())
    defines = {a.name: values[a.name] for a in spec.axes if a.name in values}
    defines["TERRAIN_SHADING_ATMOSPHERE"] = 0
    shaders = Path(bundled_manifest()).parent
    pp = Preprocessor([str(shaders)])
    files = {"tile": ("tile.vert", "tile.frag"), "compose": ("screen_pass.vert", "compose.frag")}[program]
    units = {stage: pp.preprocess(str(shaders / name), target="gl330", defines=dict(defines))
             for stage, name in zip(("vertex", "fragment"), files)}
    return pipeline.cache.adhoc(f"{program}_no_atmosphere", units)


def _timers(stats) -> dict:
    """A frame's stages as the profiler's timers name them (FrameProfiler, llvmpipe fallback)."""
    from shaderkit.renderer.gpu.profiler import FrameProfiler

    profiler = FrameProfiler(_FakeCtx(), gpu=False)  # its bookkeeping only: llvmpipe's fallback
    profiler.begin_frame()
    profiler.end_frame(stats, stats.total_ms)
    return {n: t.last for n, t in profiler.timers.items() if t.last is not None and t.group in ("GPU", "CPU")
            and n in STAGE_ORDER}


class _FakeCtx:
    def __init__(self):
        self.info = {"GL_RENDERER": "llvmpipe"}  # what FrameProfiler reads of a context


def _interleaved(pipeline, camera, runs: dict, reps: int) -> dict:
    frames = interleaved_frames(pipeline, camera, runs, reps)
    out = {}
    for label, fs in frames.items():
        totals = [f.stats.total_ms for f in fs]
        timers = [_timers(f.stats) for f in fs]
        names = sorted({n for t in timers for n in t}, key=STAGE_ORDER.index)
        out[label] = {"frame_ms": statistics.median(totals), "range_ms": [min(totals), max(totals)],
                      "stages_ms": {n: statistics.median(t.get(n, 0.0) for t in timers) for n in names},
                      "image": fs[-1].image, "forward": pipeline.is_forward(runs[label][0])}
    return out


def count_fragments(pipeline, camera, settings) -> dict:
    """Occlusion-query counts of the tile geometry in the forward framebuffer."""
    import moderngl

    ctx = pipeline.ctx
    frame = pipeline.render(camera, settings.replace(forward=False))
    terrain = int((pipeline.targets.gbuffer.read_all("position")[..., 3] > 0).sum())
    forward = settings.replace(forward=True)
    handle = pipeline.programs_for(forward)["tile"]
    pipeline.render(camera, forward)  # binds the UBOs and the targets of a forward frame
    fbo = pipeline.forward_framebuffer()
    sky_unit = 3
    pipeline.targets.sky.texture.use(sky_unit)
    handle.set(texin_atmosphere=sky_unit)
    out = {"terrain_pixels": terrain, "pixels": int(frame.image.shape[0] * frame.image.shape[1]),
           "tiles": frame.stats.tiles}
    for label, sort, depth in (("rasterised", "sw_corner", False), ("passed_sorted", "sw_corner", True),
                               ("passed_random", "off", True)):
        _, tiles = pipeline.select(camera, settings.replace(sort=sort))
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        if depth:
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<"
        else:
            ctx.disable(moderngl.DEPTH_TEST)
        query = ctx.query(samples=True)
        with query:
            pipeline.drawer.draw(handle, tiles, camera.position)
        ctx.finish()
        out[label] = int(query.samples)
    ctx.disable(moderngl.DEPTH_TEST)
    t = max(terrain, 1)
    out.update(overdraw_rasterised=out["rasterised"] / t, overdraw_sorted=out["passed_sorted"] / t,
               overdraw_random=out["passed_random"] / t)
    return out


def bench_view(pipeline, camera, reps: int) -> dict:
    configs = configurations()
    runs = {label: (s, {}) for label, s in configs.items()}
    runs["deferred phong, no atmosphere"] = (configs["deferred phong"], {
        "compose": _no_atmosphere(pipeline, "compose", configs["deferred phong"])})
    runs["forward phong, no atmosphere"] = (configs["forward phong"], {
        "tile": _no_atmosphere(pipeline, "tile", configs["forward phong"])})
    r = _interleaved(pipeline, camera, runs, reps)
    images = {k: v.pop("image") for k, v in r.items()}

    def diff(a, b):
        return int(np.abs(images[a].astype(np.int16) - images[b].astype(np.int16)).max())

    fig2 = []
    for shading in ("flat", "phong"):
        f, d = r[f"forward {shading}"], r[f"deferred {shading}"]
        fig2.append({"shading": shading, "forward_ms": f["frame_ms"], "forward_range": f["range_ms"],
                     "deferred_ms": d["frame_ms"], "deferred_range": d["range_ms"],
                     "gain": f["frame_ms"] / d["frame_ms"], "max_pixel_diff": diff(f"forward {shading}",
                                                                                  f"deferred {shading}"),
                     "forward_is_forward": f["forward"], "deferred_is_forward": d["forward"]})
    base = r["deferred phong"]["frame_ms"]
    fig3 = [{"config": label, "frame_ms": r[label]["frame_ms"], "range_ms": r[label]["range_ms"],
             "cost": r[label]["frame_ms"] / base - 1.0, "fps_change": base / r[label]["frame_ms"] - 1.0}
            for label in FIG3]
    fig4 = {label: r[label]["stages_ms"] for label in FIG2 + FIG3[1:]}
    d, dn = r["deferred phong"], r["deferred phong, no atmosphere"]
    f, fn = r["forward phong"], r["forward phong, no atmosphere"]
    fr = r["forward phong, random order"]
    atmosphere = {
        "compose_ms": d["stages_ms"].get("compose", 0.0), "compose_no_atmosphere_ms": dn["stages_ms"].get("compose", 0.0),
        "forward_tiles_ms": f["stages_ms"].get("tiles", 0.0),
        "forward_tiles_no_atmosphere_ms": fn["stages_ms"].get("tiles", 0.0),
        "forward_tiles_random_ms": fr["stages_ms"].get("tiles", 0.0),
        "deferred_no_atmosphere_frame_ms": dn["frame_ms"], "forward_no_atmosphere_frame_ms": fn["frame_ms"],
        "gain_no_atmosphere": fn["frame_ms"] / dn["frame_ms"],
        "no_atmosphere_image_differs": diff("deferred phong", "deferred phong, no atmosphere") > 0,
    }
    atmosphere["share_of_compose"] = 1.0 - atmosphere["compose_no_atmosphere_ms"] / max(atmosphere["compose_ms"], 1e-9)
    # the atmosphere's cost where each pipeline runs it: forward (tile stage) / deferred (compose)
    atmosphere["deferred_atmosphere_ms"] = atmosphere["compose_ms"] - atmosphere["compose_no_atmosphere_ms"]
    atmosphere["forward_atmosphere_ms"] = atmosphere["forward_tiles_ms"] - atmosphere["forward_tiles_no_atmosphere_ms"]
    atmosphere["atmosphere_cost_ratio"] = (atmosphere["forward_atmosphere_ms"]
                                           / max(atmosphere["deferred_atmosphere_ms"], 1e-9))
    overdraw = count_fragments(pipeline, camera, configs["deferred phong"])
    tick()
    return {"fig2": fig2, "fig3": fig3, "fig4": fig4, "atmosphere": atmosphere, "overdraw": overdraw}


def view_steps(reps: int) -> int:
    """The ticks of ``bench_view``: every configuration's frames (a warm-up + ``reps``), the
    fragment counts."""
    return len(configurations()) * (reps + 1) + 1


def _fmt_range(ms, rng) -> str:
    return f"{ms:7.1f} [{rng[0]:.1f}-{rng[1]:.1f}]"


def print_tables(results: dict) -> None:
    p = print
    p(f"bench pipeline on {results['device']}: CPU ms around ctx.finish(), median [min-max] of "
      f"{results['reps']} interleaved frames, {results['seconds']:.0f} s")
    p("\nfig 2  forward vs deferred, effects off")
    p(f"{'view':<24}{'shading':<8}{'forward ms':>24}{'deferred ms':>24}  gain (fwd/def)  max diff")
    for run in results["runs"]:
        for row in run["fig2"]:
            p(f"{run['view']:<24}{row['shading']:<8}{_fmt_range(row['forward_ms'], row['forward_range']):>24}"
              f"{_fmt_range(row['deferred_ms'], row['deferred_range']):>24}  {row['gain']:8.3f}"
              f"{row['max_pixel_diff']:>10}")
    p("\nfig 3  effects, deferred + phong: frame ms, cost = frame / no effects - 1")
    labels = FIG3
    p(f"{'view':<24}" + "".join(f"{lab[:18]:>20}" for lab in labels))
    for run in results["runs"]:
        p(f"{run['view']:<24}" + "".join(f"{row['frame_ms']:>10.1f} ({row['cost']:+5.0%})" for row in run["fig3"]))
    p("\nfig 4  per stage (profiler timers), ms")
    for run in results["runs"]:
        p(f"  {run['view']}")
        for label, stages in run["fig4"].items():
            p(f"    {label:<24}" + "  ".join(f"{n} {v:6.1f}" for n, v in stages.items()))
    p("\noverdraw and atmosphere")
    p(f"{'view':<24}{'overdraw':>9}{'raster':>8}{'random':>8}{'gain flat':>10}{'gain phong':>11}"
      f"{'gain no-atm':>12}{'atm/compose':>12}{'atm ms def':>11}{'atm ms fwd':>11}{'fwd/def':>8}"
      f"{'fwd tiles rnd/sorted':>21}")
    for run in results["runs"]:
        o, a = run["overdraw"], run["atmosphere"]
        g = {row["shading"]: row["gain"] for row in run["fig2"]}
        p(f"{run['view']:<24}{o['overdraw_sorted']:9.2f}{o['overdraw_rasterised']:8.2f}{o['overdraw_random']:8.2f}"
          f"{g['flat']:10.3f}{g['phong']:11.3f}{a['gain_no_atmosphere']:12.3f}{a['share_of_compose']:12.0%}"
          f"{a['deferred_atmosphere_ms']:11.1f}{a['forward_atmosphere_ms']:11.1f}{a['atmosphere_cost_ratio']:8.2f}"
          f"{a['forward_tiles_random_ms'] / max(a['forward_tiles_ms'], 1e-9):21.2f}")


def plot(results: dict, directory: Path) -> list[Path]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    runs = results["runs"]
    views = [r["view"] for r in runs]
    x = np.arange(len(views))
    paths = []

    def figure(name, title, ylabel, ranges=False):
        fig = Figure(figsize=(max(8, 1.4 * len(views) + 3), 4.5), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        ax.set_title(f"{title}\n{results['device']}, median of {results['reps']}"
                     + (" (whiskers: min-max)" if ranges else ""), fontsize=9)
        ax.set_ylabel(ylabel)
        ax.set_xticks(x)
        ax.set_xticklabels(views, rotation=15, fontsize=7)
        return fig, ax, directory / name

    def save(fig, ax, path):
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path)
        paths.append(path)

    fig, ax, path = figure("pipeline_fig2.png", "fig 2: forward vs deferred, effects off", "frame ms",
                            ranges=True)
    width = 0.2
    for i, (key, shading) in enumerate((("forward", "flat"), ("deferred", "flat"), ("forward", "phong"),
                                        ("deferred", "phong"))):
        rows = [next(r for r in run["fig2"] if r["shading"] == shading) for run in runs]
        ms = np.array([r[f"{key}_ms"] for r in rows])
        lo = ms - np.array([r[f"{key}_range"][0] for r in rows])
        hi = np.array([r[f"{key}_range"][1] for r in rows]) - ms
        ax.bar(x + (i - 1.5) * width, ms, width, yerr=[lo, hi], capsize=2, label=f"{key} {shading}")
    save(fig, ax, path)

    fig, ax, path = figure("pipeline_fig3.png", "fig 3: cost of SSAO and shadows (deferred, phong)",
                           "frame time / no effects - 1 (%)")
    width = 0.8 / (len(FIG3) - 1)
    for i, label in enumerate(FIG3[1:]):
        ax.bar(x + (i - (len(FIG3) - 2) / 2) * width,
               [100 * next(r for r in run["fig3"] if r["config"] == label)["cost"] for run in runs], width, label=label)
    save(fig, ax, path)

    fig, ax, path = figure("pipeline_fig4.png", "fig 4: per-stage split (profiler timers), forward | deferred | "
                           "ssao+shadows original | horizon+raymarch (phong)", "ms")
    chosen = ("forward phong", "deferred phong", "ssao+shadows original", "horizon+raymarch")
    width = 0.8 / len(chosen)
    colours = dict(zip(STAGE_ORDER, ("tab:blue", "tab:purple", "tab:gray", "tab:orange", "tab:green", "tab:red")))
    for i, label in enumerate(chosen):
        bottom = np.zeros(len(runs))
        for part in STAGE_ORDER:
            vals = np.array([run["fig4"][label].get(part, 0.0) for run in runs])
            if vals.any():
                ax.bar(x + (i - (len(chosen) - 1) / 2) * width, vals, width * 0.95, bottom=bottom,
                       color=colours[part], label=part if i == 0 or part not in
                       {s for lab in chosen[:i] for s in runs[0]["fig4"][lab]} else None)
                bottom += vals
    save(fig, ax, path)

    fig, ax, path = figure("pipeline_overdraw.png", "deferred gain vs overdraw (front to back) and the "
                           "atmosphere's share of compose", "ratio")
    ax.plot(x, [run["overdraw"]["overdraw_sorted"] for run in runs], "o-", label="overdraw (depth-passing / terrain px)")
    for shading in ("flat", "phong"):
        ax.plot(x, [next(r for r in run["fig2"] if r["shading"] == shading)["gain"] for run in runs], "s--",
                label=f"deferred gain, {shading} (forward / deferred)")
    ax.plot(x, [run["atmosphere"]["gain_no_atmosphere"] for run in runs], "^:", label="deferred gain, phong, no atmosphere")
    ax.plot(x, [run["atmosphere"]["share_of_compose"] for run in runs], "d-.", label="atmosphere share of compose")
    ax.plot(x, [run["atmosphere"]["atmosphere_cost_ratio"] for run in runs], "x-",
            label="atmosphere ms, forward / deferred")
    ax.axhline(1.0, color="k", linewidth=0.5)
    save(fig, ax, path)
    return paths


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--browser" in argv:   # the second machine: SwiftShader through /view (its own options)
        from benchmarks import pipeline_browser_bench

        return pipeline_browser_bench.main([a for a in argv if a != "--browser"])
    parser = argparse.ArgumentParser(prog="shaderkit bench pipeline", description=__doc__.split("\n")[0])
    parser.add_argument("--browser", action="store_true",
                        help="figures 2 and 4 in Chromium's SwiftShader through /view against llvmpipe "
                             "(see `bench pipeline --browser --help`)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--reps", type=int, default=3, help="timed frames per configuration (median); more: slower")
    parser.add_argument("--quick", action="store_true", help="640x360 and the first view only")
    parser.add_argument("--no-plots", action="store_true", help="write no PNGs")
    args = parser.parse_args(argv)
    os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.presets import preset_camera

    ctx = create_context()
    scenes = _scenes()
    scenes = scenes[:1] if args.quick else scenes
    sizes = SIZES[:1] if args.quick else SIZES
    results = {"device": ctx.info["GL_RENDERER"], "reps": args.reps, "runs": [],
               "note": "no GPU machine: llvmpipe (software rasteriser on the CPU), CPU time around ctx.finish()"}
    started = time.perf_counter()
    with steps("pipeline", len(scenes) * len(sizes) * view_steps(args.reps) + (0 if args.no_plots else 1)):
        for name, source in scenes:
            pipeline = Pipeline(ctx, source, profile=True)
            try:
                for size in sizes:
                    stage(f"{name} {size[0]}x{size[1]}")
                    run = {"view": f"{name} {size[0]}x{size[1]}", "preset": name, "size": list(size)}
                    run.update(bench_view(pipeline, preset_camera(name, size), args.reps))
                    results["runs"].append(run)
            finally:
                pipeline.release()
        results["seconds"] = time.perf_counter() - started
        save_results("pipeline", results)
        if not args.no_plots:
            stage("plots")
            results["plots"] = [str(p.relative_to(ROOT)) for p in plot(results, PLOTS)]
            tick()
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print_tables(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
