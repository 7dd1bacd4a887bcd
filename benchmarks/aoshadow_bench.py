"""AO and shadow benchmark: every SSAO and shadow variant, speed next to error against the CPU
ground truth (renderer/groundtruth.py), plus the compact G-buffer.

Scene: grossglockner on the Austria DEM (../shared/data/austria_dem_wgs84.tif; without it the
embedded DEM's preset, with a message), 640x360, a fixed low sun (azimuth 135 deg, elevation 12 deg).
Time: CPU ms around ctx.finish() per pass (GPU timer queries mean nothing on llvmpipe), median
of ``--reps`` frames after a warm-up.  Errors on terrain pixels of a 4-pixel lattice within the
ground-truth heightfield (60 km around the camera):
- AO: mean abs error and RMSE of the SSAO buffer against the cosine-weighted sky visibility
  within the SSAO radius (dist / 10 + 20), 16 directions.  The original's (1 - occ/N)^3 is a
  different quantity; the error says how far it is from the physical one.
- Shadows: fraction of misclassified sun-facing pixels.  The shadow term is read from images:
  s = (lit - method) / (lit - no sun); shadowed when s > 0.5; pixels with lit - no sun < 30/765
  (facing away from the sun, or drowned in atmosphere) are left out.
- Compact G-buffer: bytes per pixel, geometry-pass time and the max relative error of the
  reconstructed positions against the RGBA32F ones.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import note, save_results, stage, steps, tick

ROOT = Path(__file__).resolve().parent.parent
AUSTRIA_DEM = ROOT.parent / "shared" / "data" / "austria_dem_wgs84.tif"
SIZE = (640, 360)
SUN_AZIMUTH, SUN_ELEVATION = 135.0, 12.0
HF_HALF_EXTENT = 60000.0
LATTICE = 4

AO_RUNS = {
    "kernel32 (original)": {},
    "kernel32 blur fix": {"ssao_blur_fix": True},
    "kernel16": {"ssao_kernel": 16},
    "kernel64": {"ssao_kernel": 64},
    "kernel32 sample falloff": {"ssao_sample_falloff": True},
    "kernel32 half res": {"ssao_half_res": True, "ssao_blur_fix": True},
    "kernel32 half res + falloff": {"ssao_half_res": True, "ssao_blur_fix": True, "ssao_sample_falloff": True},
    "horizon 4x8": {"ssao_method": "horizon", "ssao_blur_fix": True},
    "horizon 4x16": {"ssao_method": "horizon", "ssao_kernel": 64, "ssao_blur_fix": True},
    "horizon 4x8 half res": {"ssao_method": "horizon", "ssao_half_res": True, "ssao_blur_fix": True},
    "kernel32 compact gbuffer": {"compact_gbuffer": True},
}
SHADOW_RUNS = {
    "csm 4096 (original)": {"csm": True},
    "csm 4096 far fix": {"csm": True, "csm_far_fix": True},
    "csm 4096 skip empty": {"csm": True, "csm_skip_empty": True},
    "csm 2048 skip + fix": {"csm": True, "shadow_map_size": 2048, "csm_skip_empty": True, "csm_far_fix": True},
    "raymarch 1024 x 64": {"raymarch_shadows": True, "heightmap_size": 1024},
    "raymarch 2048 x 32": {"raymarch_shadows": True, "shadow_ray_steps": 32},
    "raymarch 2048 x 64": {"raymarch_shadows": True},
    "raymarch 2048 x 128": {"raymarch_shadows": True, "shadow_ray_steps": 128},
}


def _scene():
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    if AUSTRIA_DEM.exists():
        from shaderkit.renderer.terrain.dem import read_geotiff

        dem = read_geotiff(AUSTRIA_DEM)
        return "grossglockner", dem, DemTileSource(dem)
    note(f"bench aoshadow: {AUSTRIA_DEM} not found: using the embedded DEM")
    from shaderkit.renderer.scene.presets import DEFAULT_PRESET
    from shaderkit.renderer.terrain.dem import load_jacksboro

    dem = load_jacksboro()
    return DEFAULT_PRESET, dem, DemTileSource(dem)


def _median_frames(pipeline, camera, settings, reps, before=None):
    """The last of ``reps`` frames after a warm-up, and the median stage times (a tick per frame)."""
    pipeline.render(camera, settings)  # warm-up: programs, tiles, targets
    tick()
    frames = []
    for _ in range(reps):
        if before:
            before()
        frames.append(pipeline.render(camera, settings))
        tick()
    stages = {k: statistics.median(f.stats.stages_ms.get(k, 0.0) for f in frames) for k in frames[-1].stats.stages_ms}
    return frames[-1], stages


def _read_ao(pipeline) -> np.ndarray:
    tex = pipeline.targets.ssao[0].texture
    w, h = tex.size
    return np.frombuffer(tex.read(), np.uint8).reshape(h, w)[::-1] / 255.0


def step_count(reps: int) -> int:
    """Frames (``_median_frames``: reps + 1 each), the dark frame and the ground truth."""
    raymarch = sum(bool(kw.get("raymarch_shadows")) for kw in SHADOW_RUNS.values())
    return (1 + len(AO_RUNS) + len(SHADOW_RUNS) + raymarch + 1) * (reps + 1) + 2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench aoshadow", description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--reps", type=int, default=3, help="timed frames per configuration")
    args = parser.parse_args(argv)
    from shaderkit.renderer.gpu.compact_gbuffer import BYTES_PER_PIXEL, reconstruct_positions
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.reference import groundtruth as gt
    from shaderkit.renderer.scene.presets import preset_camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.scene.sun import light_direction

    started = time.perf_counter()
    preset_name, dem, source = _scene()
    camera = preset_camera(preset_name, SIZE)
    light = tuple(float(v) for v in light_direction(SUN_AZIMUTH, 90.0 - SUN_ELEVATION)) + (0.0,)
    base = RenderSettings(sun_light_dir=light)
    ctx = create_context()
    pipeline = Pipeline(ctx, source, profile=True)
    results = {"device": ctx.info["GL_RENDERER"], "scene": preset_name, "size": f"{SIZE[0]}x{SIZE[1]}",
               "reps": args.reps, "sun": {"azimuth": SUN_AZIMUTH, "elevation": SUN_ELEVATION}}
    with steps("aoshadow", step_count(args.reps)):
        try:
            stage("no effects")
            lit_frame, lit_stages = _median_frames(pipeline, camera, base, args.reps)
            pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
            lit = lit_frame.image.astype(np.float64).sum(-1)
            dark = pipeline.render(camera, base.replace(conf={"sun_light": (1.0, 1.0, 1.0, 0.0)})).image
            tick()
            span = lit - dark.astype(np.float64).sum(-1)

            lat, lon = (float(v) for v in camera.lat_lon_alt()[:2])
            hf = gt.Heightfield.from_dem(dem, lat, lon, HF_HALF_EXTENT)
            world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
            lattice = np.zeros(pos.shape[:2], bool)
            lattice[LATTICE // 2::LATTICE, LATTICE // 2::LATTICE] = True
            horizontal = np.hypot(pos[..., 0], pos[..., 1])
            terrain = (pos[..., 3] > 0) & lattice & (horizontal < 0.9 * HF_HALF_EXTENT)
            stage("ground truth")
            t0 = time.perf_counter()
            truth = gt.per_pixel(hf, world, None, terrain, sun=(SUN_AZIMUTH, SUN_ELEVATION),
                                 radius=gt.ssao_radius(pos[..., 3]), directions=16)
            tick()
            results["ground_truth"] = {"seconds": time.perf_counter() - t0, "pixels": int(terrain.sum()),
                                       "heightfield": hf.name, "shadowed_fraction": float(np.nanmean(truth.shadow[terrain]))}
            results["baseline_stages_ms"] = lit_stages

            results["ao"] = []
            for label, kw in AO_RUNS.items():
                stage(f"ao {label}")
                frame, stages = _median_frames(pipeline, camera, base.replace(ssao=True, **kw), args.reps)
                err = _read_ao(pipeline)[terrain] - truth.ao[terrain]
                results["ao"].append({"method": label, "settings": kw, "ssao_ms": stages.get("ssao", 0.0),
                                      "geometry_ms": stages["geometry"], "compose_ms": stages["compose"],
                                      "mae": float(np.mean(np.abs(err))), "rmse": float(np.sqrt(np.mean(err ** 2)))})

            usable = terrain & (span > 30)
            results["shadows"] = []
            for label, kw in SHADOW_RUNS.items():
                stage(f"shadows {label}")
                s = base.replace(**kw)
                rebuild = (lambda: setattr(pipeline.heightmap, "_key", None)) if kw.get("raymarch_shadows") else None
                frame, stages = _median_frames(pipeline, camera, s, args.reps, before=rebuild)
                cached = _median_frames(pipeline, camera, s, args.reps)[1] if rebuild else stages
                img = frame.image.astype(np.float64).sum(-1)
                shadowed = (lit - img) > 0.5 * span
                wrong = shadowed[usable] != (truth.shadow[usable] > 0.5)
                results["shadows"].append({
                    "method": label, "settings": kw, "shadows_ms": stages.get("shadows", 0.0),
                    "shadows_cached_ms": cached.get("shadows", 0.0), "compose_ms": stages["compose"],
                    "compose_extra_ms": stages["compose"] - lit_stages["compose"],
                    "cascades_drawn": frame.stats.cascades_drawn, "misclassified": float(wrong.mean()),
                    "pixels": int(usable.sum())})

            stage("compact G-buffer")
            compact, c_stages = _median_frames(pipeline, camera, base.replace(compact_gbuffer=True), args.reps)
            rebuilt = reconstruct_positions(camera, pipeline.targets.gbuffer.read_depth())
            both = (pos[..., 3] > 0) & (rebuilt[..., 3] > 0)
            rel = np.linalg.norm(rebuilt[..., :3] - pos[..., :3], axis=-1)[both] / pos[..., 3][both]
            diff = (np.abs(compact.image.astype(int) - lit_frame.image) > 2).any(-1)
            results["gbuffer"] = [
                {"layout": "original", "bytes_per_pixel": BYTES_PER_PIXEL["original"],
                 "geometry_ms": lit_stages["geometry"], "compose_ms": lit_stages["compose"]},
                {"layout": "compact (reverse-Z D32F)", "bytes_per_pixel": BYTES_PER_PIXEL["compact"],
                 "geometry_ms": c_stages["geometry"], "compose_ms": c_stages["compose"],
                 "max_relative_error": float(rel.max()), "median_relative_error": float(np.median(rel)),
                 "p999_relative_error": float(np.quantile(rel, 0.999)),
                 "distance_range_m": [float(pos[..., 3][both].min()), float(pos[..., 3][both].max())],
                 "pixels_differing_gt2": float(diff.mean())}]
        finally:
            pipeline.release()
            ctx.release()
    results["seconds"] = time.perf_counter() - started
    save_results("aoshadow", results)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        _print(results)
    return 0


def _print(r: dict) -> None:
    p = print
    p(f"AO and shadows on {r['device']}: {r['scene']} {r['size']}, sun az {r['sun']['azimuth']} el "
      f"{r['sun']['elevation']}, CPU ms around ctx.finish(), median of {r['reps']}")
    g = r["ground_truth"]
    p(f"ground truth: {g['pixels']} lattice pixels in {g['seconds']:.1f} s; {g['shadowed_fraction']:.1%} shadowed")
    p(f"\n{'AO method':<30} {'ssao ms':>8} {'MAE':>7} {'RMSE':>7}")
    for a in r["ao"]:
        p(f"{a['method']:<30} {a['ssao_ms']:8.1f} {a['mae']:7.3f} {a['rmse']:7.3f}")
    p(f"\n{'shadow method':<24} {'shadow ms':>9} {'cached':>7} {'+compose':>9} {'cascades':>8} {'wrong':>7}")
    for s in r["shadows"]:
        p(f"{s['method']:<24} {s['shadows_ms']:9.1f} {s['shadows_cached_ms']:7.1f} {s['compose_extra_ms']:9.1f} "
          f"{s['cascades_drawn']:8} {s['misclassified']:7.2%}")
    p(f"\n{'G-buffer':<26} {'B/px':>5} {'geometry ms':>12} {'rel err median / 99.9% / max':>30}")
    for b in r["gbuffer"]:
        err = (f"{b['median_relative_error']:.1e} / {b['p999_relative_error']:.1e} / {b['max_relative_error']:.1e}"
               if "max_relative_error" in b else "-")
        p(f"{b['layout']:<26} {b['bytes_per_pixel']:5} {b['geometry_ms']:12.1f} {err:>30}")


if __name__ == "__main__":
    sys.exit(main())
