"""Shadow truth benchmark: how much of the CSMs' error is the surface the ground truth uses.

``bench effects`` judges every shadow method against the exact shadow on the DEM (bilinear).
The renderer draws the DEM resampled into 65 x 65 tiles, whose surface differs by metres, which
moves shadow edges far at a low sun.  Here the same views are judged twice, per pixel from the
shadow read-out (``RenderSettings.shadow_readout``, term > 0.5), on the lattice ``bench
effects`` uses, for terrain within NEAR_M of the camera:
- against the DEM (as ``bench effects``);
- against the frame's own tile surface (``Heightfield.from_tiles``), each receiver on the zoom of
  the tile drawn under it (its occluders then on that zoom too: an approximation where zooms meet).
It also reports which false shadows only the bias fix (``CSM_BIAS_FIX``) has, and how many of
them are shadows of the tile surface.  Speed: the shadow stage + compose time of each method
relative to the original CSM (median of 3).

Views: grossglockner at 5 deg and karwendel at 30 deg, 640x360, sun azimuth 135 (the two views
RESULTS.md discusses).  Needs ../shared/data/austria_dem_wgs84.tif.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from benchmarks import save_results, stage, steps, tick
from benchmarks.aoshadow_bench import AUSTRIA_DEM, _median_frames
from benchmarks.effects_bench import CSM_FIXES, SUN_AZIMUTH, _light

VIEWS = (("grossglockner", 5.0), ("karwendel", 30.0))
SIZE = (640, 360)
NEAR_M = 6000.0          # receivers judged: their occluders lie within TILE_EXTENT_M at 5 deg
TILE_EXTENT_M = 30000.0  # half side of the tile heightfields
METHODS = {"csm original": {"csm": True}, "csm all fixes": CSM_FIXES,
           "raymarch 2048 x 128": {"raymarch_shadows": True, "shadow_ray_steps": 128}}


def _view(pipeline, dem, source, preset: str, elevation: float) -> dict:
    from shaderkit.renderer.reference import groundtruth as gt
    from shaderkit.renderer.scene.presets import preset_camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.geo import tile_bounds

    camera = preset_camera(preset, SIZE)
    base = RenderSettings(sun_light_dir=_light(elevation))
    stage(f"{preset} {elevation:g} deg: ground truths")
    frame = pipeline.render(camera, base)
    tick()
    pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    lattice = np.zeros(pos.shape[:2], bool)
    lattice[2::4, 2::4] = True
    judged = lattice & (pos[..., 3] > 0) & (np.hypot(pos[..., 0], pos[..., 1]) < NEAR_M)
    world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
    lat, lon = (float(v) for v in camera.lat_lon_alt()[:2])
    sun = (SUN_AZIMUTH, elevation)

    def shadow_on(hf):
        return gt.per_pixel(hf, world, None, judged, sun=sun).shadow > 0.5
    # each receiver on the zoom of the tile drawn under it (the frame's tiles do not overlap)
    zoom_at = np.full(judged.shape, -1)
    for t in frame.tiles:
        b = tile_bounds(t)
        zoom_at[judged & (world[..., 0] >= b.xmin) & (world[..., 0] < b.xmax)
                & (world[..., 1] >= b.ymin) & (world[..., 1] < b.ymax)] = t.z
    zooms = sorted(set(np.unique(zoom_at[judged]).tolist()) - {-1})
    truths = {"dem": shadow_on(gt.Heightfield.from_dem(dem, lat, lon, TILE_EXTENT_M))}
    tick()
    on_tiles = np.zeros_like(judged)
    for z in zooms:
        here = zoom_at == z
        on_tiles[here] = shadow_on(gt.Heightfield.from_tiles(source, lat, lon, TILE_EXTENT_M, z))[here]
    tick()
    truths[f"tiles z{'/'.join(map(str, zooms))}"] = on_tiles

    shadowed, cost = {}, {}
    _, plain = _median_frames(pipeline, camera, base, 3)
    for name, kw in METHODS.items():
        stage(f"{preset} {elevation:g} deg: {name}")
        _, stages = _median_frames(pipeline, camera, base.replace(**kw), 3)
        cost[name] = stages.get("shadows", 0.0) + stages["compose"] - plain["compose"]
        shadowed[name] = pipeline.render(camera, base.replace(shadow_readout=True, **kw)).image[..., 0] > 127
        tick()
    n = int(judged.sum())
    rows = [{"method": m, "truth": t, "time_ratio": cost[m] / cost["csm original"],
             "false_lit": float((judged & truth & ~s).sum() / n), "false_shadow": float((judged & ~truth & s).sum() / n)}
            for m, s in shadowed.items() for t, truth in truths.items()]
    fix_only = judged & ~truths["dem"] & shadowed["csm all fixes"] & ~shadowed["csm original"]
    return {"preset": preset, "elevation": elevation, "pixels": n, "zooms": zooms, "rows": rows,
            "fix_only_false_shadow": int(fix_only.sum()), "of_them_shadowed_on_tiles": int((fix_only & on_tiles).sum())}


STEPS_PER_VIEW = 3 + 4 + len(METHODS) * 5   # frame, truths; plain and each method x (1 + 3), readout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench shadowtruth", description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    args = parser.parse_args(argv)
    if not AUSTRIA_DEM.exists():
        print(f"bench shadowtruth: needs {AUSTRIA_DEM}", file=sys.stderr)
        return 2
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.dem import read_geotiff
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    dem = read_geotiff(AUSTRIA_DEM)
    source = DemTileSource(dem)
    ctx = create_context()
    pipeline = Pipeline(ctx, source, profile=True)
    device = ctx.info["GL_RENDERER"]
    try:
        with steps("shadowtruth", len(VIEWS) * STEPS_PER_VIEW):
            views = [_view(pipeline, dem, source, preset, elevation) for preset, elevation in VIEWS]
    finally:
        pipeline.release()
        ctx.release()
    results = {"device": device, "near_m": NEAR_M, "views": views}
    save_results("shadowtruth", results)
    if args.json:
        print(json.dumps(results))
        return 0
    for v in views:
        print(f"\n{v['preset']} {SIZE[0]}x{SIZE[1]}, sun {v['elevation']:g} deg: {v['pixels']} lattice pixels "
              f"within {NEAR_M / 1000:g} km")
        print(f"  {'method':<22} {'truth':<12} {'time':>5} {'false lit':>9} {'false shadow':>12}")
        for r in v["rows"]:
            print(f"  {r['method']:<22} {r['truth']:<12} {r['time_ratio']:5.2f} {r['false_lit']:9.2%} "
                  f"{r['false_shadow']:12.2%}")
        print(f"  false shadows only the bias fix has: {v['fix_only_false_shadow']}, "
              f"{v['of_them_shadowed_on_tiles']} of them shadowed on the tiles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
