"""Renderer benchmark: variants vs. an uber-shader, tile sorting, quality, compile cost.

Per scene (Austria DEM: grossglockner, karwendel when ../shared/data is there; else the
embedded DEM's preset) and size (640x360, 1280x720), CPU time per stage around ctx.finish()
(GPU timer queries mean nothing on llvmpipe), medians of ``--reps`` frames after a warm-up:

(a) meta-compiled variants vs. one uber-shader that branches on shared_config at run time
    (the original's way).  The project shaders test their axes with ``#if`` (declarations of
    varyings and samplers differ per variant), so injecting ``#define OVERLAY_MODE
    int(conf.overlay_mode)`` fails in the preprocessor ("missing ')' in #if expression");
    benchmarks/uber/ holds tile and compose shaders written with run-time ``if``s instead,
    built from the same include files.  Both run without SSAO and shadows.  Reported: stage
    times, the uber/variant ratio and the max pixel difference of the two images.
(b) tile sorting: front to back (the original's key), nearest box first, and off (a seeded
    random order); geometry time and max pixel difference to the sorted image.
(c) quality 0.25 / 0.5 / 1 / 2: tiles, triangles, frame time, RMSE against quality 2.
(d) compile cost: first use of every overlay (driver link and first draw, apart from ours)
    vs. the same frame with every program cached.  Mesa's on-disk shader cache is disabled
    for this process (MESA_SHADER_CACHE_DISABLE) so first use means a cold compile.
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

from benchmarks import interleaved_frames, save_results, stage, steps, tick
from shaderkit.renderer.reference.uber import uber_handles

ROOT = Path(__file__).resolve().parent.parent
AUSTRIA_DEM = ROOT.parent / "shared" / "data" / "austria_dem_wgs84.tif"
UBER_DIR = Path(__file__).resolve().parent / "uber"
SIZES = ((640, 360), (1280, 720))
QUALITIES = (0.25, 0.5, 1.0, 2.0)
STAGES = ("atmosphere", "geometry", "compose")


def _interleaved(pipeline, camera, runs: dict, reps: int) -> dict:
    """``interleaved_frames`` summed up: label -> (last frame, median stage ms, median frame ms)."""
    frames = interleaved_frames(pipeline, camera, runs, reps)
    return {label: (fs[-1], {s: statistics.median(f.stats.stages_ms.get(s, 0.0) for f in fs) for s in STAGES},
                    statistics.median(f.stats.total_ms for f in fs)) for label, fs in frames.items()}


def _max_diff(a, b) -> int:
    return int(np.abs(a.astype(np.int16) - b.astype(np.int16)).max())


def _diff_fraction(a, b) -> float:
    return float((a != b).any(axis=-1).mean())


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)))


def bench_compile(ctx, source, camera) -> list[dict]:
    from shaderkit.renderer.gpu.pipeline import DEFAULT_MANIFEST, Pipeline
    from shaderkit.renderer.gpu.program_cache import ProgramCache
    from shaderkit.renderer.scene.settings import OVERLAY_NAMES, RenderSettings

    pipeline = Pipeline(ctx, source, cache=ProgramCache(ctx, DEFAULT_MANIFEST), profile=True)
    rows = []
    try:
        for mode, name in OVERLAY_NAMES.items():
            s = RenderSettings(overlay=mode)
            first = pipeline.render(camera, s).stats
            cached = pipeline.render(camera, s).stats
            tick(2)
            rows.append({"overlay": mode, "name": name, "compiles": first.compiles,
                         "driver_link_ms": first.driver_link_ms, "driver_first_draw_ms": first.driver_first_draw_ms,
                         "first_frame_ms": first.total_ms, "cached_frame_ms": cached.total_ms,
                         "ours_first_ms": first.total_ms - first.driver_link_ms - first.driver_first_draw_ms})
    finally:
        pipeline.release()
    return rows


def bench_scene(ctx, source, camera, reps: int) -> dict:
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.settings import OVERLAY_NAMES, RenderSettings

    pipeline = Pipeline(ctx, source, profile=True)
    out = {"uber": [], "sort": [], "quality": []}
    try:
        uber = uber_handles(pipeline.cache, UBER_DIR, ROOT / "shaders")
        configs = [RenderSettings(overlay=m) for m in OVERLAY_NAMES] + [RenderSettings(normal_mode=0)]
        for s in configs:
            ab = _interleaved(pipeline, camera, {"variant": (s, {}), "uber": (s, uber)}, reps)
            (v_frame, v_stages, v_total), (u_frame, u_stages, u_total) = ab["variant"], ab["uber"]
            vg, ug = v_stages["geometry"] + v_stages["compose"], u_stages["geometry"] + u_stages["compose"]
            out["uber"].append({
                "overlay": s.overlay, "normal_mode": s.normal_mode, "variant_ms": v_stages,
                "uber_ms": u_stages, "variant_frame_ms": v_total, "uber_frame_ms": u_total,
                "ratio_geometry_compose": ug / vg if vg else None,
                "max_pixel_diff": _max_diff(v_frame.image, u_frame.image),
                "pixels_differing": _diff_fraction(v_frame.image, u_frame.image)})
        sorts = _interleaved(pipeline, camera, {k: (RenderSettings(sort=k), {})
                                                for k in ("sw_corner", "nearest", "off")}, reps)
        for sort, (frame, stages, total) in sorts.items():
            out["sort"].append({"sort": sort, "geometry_ms": stages["geometry"], "frame_ms": total,
                                "max_pixel_diff": _max_diff(frame.image, sorts["sw_corner"][0].image),
                                "pixels_differing": _diff_fraction(frame.image, sorts["sw_corner"][0].image)})
        quality = _interleaved(pipeline, camera, {q: (RenderSettings(quality=q), {}) for q in QUALITIES}, reps)
        best = quality[QUALITIES[-1]][0].image
        for q, (frame, stages, total) in quality.items():
            out["quality"].append({"quality": q, "tiles": frame.stats.tiles, "triangles": frame.stats.triangles,
                                   "geometry_ms": stages["geometry"], "frame_ms": total,
                                   "rmse_vs_best": _rmse(frame.image, best)})
    finally:
        pipeline.release()
    return out


def _scenes():
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    if AUSTRIA_DEM.exists():
        from shaderkit.renderer.terrain.dem import read_geotiff

        source = DemTileSource(read_geotiff(AUSTRIA_DEM))
        return [("grossglockner", source), ("karwendel", source)]
    from shaderkit.renderer.scene.presets import DEFAULT_PRESET
    from shaderkit.renderer.terrain.dem import load_jacksboro

    return [(DEFAULT_PRESET, DemTileSource(load_jacksboro()))]


def frame_count(scenes: int, sizes: int, reps: int) -> int:
    """The frames of a run: per scene the compile cost's two per overlay (first size only), per
    scene and size the uber pairs, the sorts and the qualities (a warm-up frame each)."""
    from shaderkit.renderer.scene.settings import OVERLAY_NAMES

    per_view = (len(OVERLAY_NAMES) + 1) * 2 * (1 + reps) + (3 + len(QUALITIES)) * (1 + reps)
    return scenes * 2 * len(OVERLAY_NAMES) + scenes * sizes * per_view


def _print(results: dict) -> None:
    p = print
    p(f"renderer benchmark on {results['device']} (CPU ms around ctx.finish(), median of {results['reps']})")
    for run in results["runs"]:
        p(f"\n== {run['preset']} {run['size']} ==")
        p("(a) variants vs uber-shader      geometry ms   compose ms   uber/variant  max diff")
        for r in run["uber"]:
            label = f"overlay {r['overlay']:>3}" + (" normals/frag" if r["normal_mode"] == 0 else "")
            p(f"    {label:<26} {r['variant_ms']['geometry']:6.1f}/{r['uber_ms']['geometry']:6.1f} "
              f"{r['variant_ms']['compose']:6.1f}/{r['uber_ms']['compose']:6.1f}   "
              f"{r['ratio_geometry_compose']:6.3f}      {r['max_pixel_diff']}")
        p("(b) tile sort                    geometry ms   frame ms   max diff  pixels differing")
        for r in run["sort"]:
            p(f"    {r['sort']:<28} {r['geometry_ms']:8.1f} {r['frame_ms']:10.1f}   {r['max_pixel_diff']:5}"
              f"     {r['pixels_differing']:.3%}")
        p("(c) quality   tiles  triangles  geometry ms  frame ms  RMSE vs q=2")
        for r in run["quality"]:
            p(f"    {r['quality']:<8} {r['tiles']:6} {r['triangles']:10} {r['geometry_ms']:11.1f} "
              f"{r['frame_ms']:9.1f}  {r['rmse_vs_best']:8.3f}")
        if run.get("compile"):
            p("(d) first use   compiles  link ms  first draw ms  ours ms  | cached frame ms")
            for r in run["compile"]:
                p(f"    {r['overlay']:>3} {r['name']:<16} {r['compiles']:3} {r['driver_link_ms']:8.1f} "
                  f"{r['driver_first_draw_ms']:10.1f} {r['ours_first_ms']:9.1f}  | {r['cached_frame_ms']:8.1f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench renderer", description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--reps", type=int, default=3, help="timed frames per configuration")
    parser.add_argument("--quick", action="store_true", help="640x360 and the first scene only")
    args = parser.parse_args(argv)
    os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")  # before the driver loads
    os.environ.setdefault("MESA_GLSL_CACHE_DISABLE", "true")
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.scene.presets import preset_camera

    ctx = create_context()
    scenes = _scenes()[:1] if args.quick else _scenes()
    sizes = SIZES[:1] if args.quick else SIZES
    results = {"device": ctx.info["GL_RENDERER"], "reps": args.reps, "runs": []}
    started = time.perf_counter()
    with steps("renderer", frame_count(len(scenes), len(sizes), args.reps), "frame"):
        for preset_name, source in scenes:
            for i, size in enumerate(sizes):
                camera = preset_camera(preset_name, size)
                stage(f"{preset_name} {size[0]}x{size[1]}")
                run = {"preset": preset_name, "size": f"{size[0]}x{size[1]}"}
                if i == 0:  # driver work barely depends on the size: once per scene, cold
                    run["compile"] = bench_compile(ctx, source, camera)
                run.update(bench_scene(ctx, source, camera, args.reps))
                results["runs"].append(run)
    results["seconds"] = time.perf_counter() - started
    save_results("renderer", results)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        _print(results)
    ctx.release()
    return 0


if __name__ == "__main__":
    sys.exit(main())
