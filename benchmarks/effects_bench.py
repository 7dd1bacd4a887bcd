"""Effects benchmark: every AO variant and shadow method, time ratio against error, on the Austria DEM.

Matrix: presets grossglockner and karwendel x 640x360 and 1280x720 x sun elevations 5, 15, 30,
60 deg (azimuth 135); ``--quick``: grossglockner, 640x360, elevations 5 and 30.  Without
../shared/data/austria_dem_wgs84.tif the embedded DEM's preset stands in (with a message).

- AO (independent of the sun, so once per preset and size): ssao-stage time relative to the
  original kernel SSAO with 64 samples at full resolution; RMSE and SSIM of the R8 AO buffer
  against the ground truth (renderer/groundtruth.py: cosine-weighted sky visibility inside the
  SSAO ball, 16 directions) on terrain pixels of a lattice (every 4th pixel at 640 wide, 8th at
  1280: the same ~11k points), sky excluded, within 54 km (inside the heightfield, before the
  50-65 km fade band has gone far).  SSIM: Gaussian window (sigma 1.5, 11 taps), C1 = 0.01^2,
  C2 = 0.03^2, on the lattice image with masked (normalised) window sums, averaged over terrain.
- Shadows (per elevation): cost = shadow stage (heightmap rebuilt every frame for the ray
  march) + compose time above the unshadowed frame, relative to the original CSM 4096; percent
  misclassified sun-facing terrain pixels (aoshadow_bench's image-based shadow term), split
  into false lit / false shadow and by view distance to explain the CSM's error.
- Compact G-buffer: bytes per pixel, (geometry + compose) time ratio (the two G-buffers rendered
  alternately, 2 x reps frames each), position error where both kept the same surface (equal
  normals) and the share of pixels where the depth tests kept different ones (seams, curtains).

Ground truth is cached (GroundTruthCache) under benchmarks/results/cache/.  The plot (time ratio
against error, one point per configuration, method means joined along the Pareto front) goes to
benchmarks/results/effects.png and is copied to benchmarks/effects.png for RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import note, save_results, stage, steps, tick
from benchmarks.aoshadow_bench import AUSTRIA_DEM, HF_HALF_EXTENT, _median_frames, _read_ao

HERE = Path(__file__).resolve().parent
CACHE = HERE / "results" / "cache"
PLOT, PLOT_COPY = HERE / "results" / "effects.png", HERE / "effects.png"
PRESETS = ("grossglockner", "karwendel")
SIZES = ((640, 360), (1280, 720))
ELEVATIONS = (5.0, 15.0, 30.0, 60.0)
QUICK = (("grossglockner",), ((640, 360),), (5.0, 30.0))
SUN_AZIMUTH = 135.0
AO_DIRECTIONS = 16
BASELINE_AO, BASELINE_SHADOW = "kernel64 (baseline)", "csm 4096 (original)"

AO_RUNS = {
    BASELINE_AO: {"ssao_kernel": 64},
    "kernel32 (default)": {},
    "kernel16": {"ssao_kernel": 16},
    "kernel8": {"ssao_kernel": 8},
    "kernel32 falloff": {"ssao_sample_falloff": True},
    "kernel32 half res": {"ssao_half_res": True, "ssao_blur_fix": True},
    "horizon 4x8": {"ssao_method": "horizon", "ssao_blur_fix": True},
    "horizon 4x16": {"ssao_method": "horizon", "ssao_kernel": 64, "ssao_blur_fix": True},
    "horizon 4x4 half res": {"ssao_method": "horizon", "ssao_kernel": 16, "ssao_half_res": True, "ssao_blur_fix": True},
    "horizon 4x8 half res": {"ssao_method": "horizon", "ssao_half_res": True, "ssao_blur_fix": True},
    "horizon 4x8 half res compact": {"ssao_method": "horizon", "ssao_half_res": True, "ssao_blur_fix": True,
                                     "compact_gbuffer": True},
    "horizon 4x8 refined": {"ssao_method": "horizon", "ssao_blur_fix": True, "ssao_horizon_refine": True},
    "horizon 4x4 half res refined": {"ssao_method": "horizon", "ssao_kernel": 16, "ssao_half_res": True,
                                     "ssao_blur_fix": True, "ssao_horizon_refine": True},
    # the flat-plane fixes (tests/renderer/test_effects_hard_cases.py): what they cost and change here
    "kernel32 guard + sky blur": {"ssao_sample_guard": True, "ssao_blur_sky": True},
    "kernel8 guard + sky blur": {"ssao_kernel": 8, "ssao_sample_guard": True, "ssao_blur_sky": True},
    "horizon 4x4 half res sky blur": {"ssao_method": "horizon", "ssao_kernel": 16, "ssao_half_res": True,
                                      "ssao_blur_fix": True, "ssao_blur_sky": True},
}
CSM_FIXES = {"csm": True, "csm_far_fix": True, "csm_horizon_fix": True, "csm_bias_fix": True, "csm_skip_empty": True}
SHADOW_RUNS = {
    BASELINE_SHADOW: {"csm": True},
    "csm 4096 far fix + skip": {"csm": True, "csm_far_fix": True, "csm_skip_empty": True},
    "csm 2048 far fix + skip": {"csm": True, "shadow_map_size": 2048, "csm_skip_empty": True, "csm_far_fix": True},
    "csm 1024 far fix + skip": {"csm": True, "shadow_map_size": 1024, "csm_skip_empty": True, "csm_far_fix": True},
    "csm 4096 all fixes + skip": CSM_FIXES,
    "csm 2048 all fixes + skip": {**CSM_FIXES, "shadow_map_size": 2048},
    "csm 1024 all fixes + skip": {**CSM_FIXES, "shadow_map_size": 1024},
    "raymarch 1024 x 32": {"raymarch_shadows": True, "heightmap_size": 1024, "shadow_ray_steps": 32},
    "raymarch 1024 x 64": {"raymarch_shadows": True, "heightmap_size": 1024},
    "raymarch 2048 x 64": {"raymarch_shadows": True},
    "raymarch 2048 x 128": {"raymarch_shadows": True, "shadow_ray_steps": 128},
}
DISTANCE_BINS = (0.0, 2000.0, 8000.0, 30000.0, 1e9)  # view distance bins of the error split (m)


# -- SSIM ---------------------------------------------------------------------------------------
def _gauss_blur(a: np.ndarray, sigma: float = 1.5, taps: int = 11) -> np.ndarray:
    x = np.arange(taps) - taps // 2
    g = np.exp(-0.5 * (x / sigma) ** 2)
    g /= g.sum()
    a = np.apply_along_axis(np.convolve, 0, a, g, mode="same")
    return np.apply_along_axis(np.convolve, 1, a, g, mode="same")


def masked_ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray, data_range: float = 1.0) -> float:
    """Mean SSIM (Wang et al. 2004: Gaussian sigma 1.5, K1 0.01, K2 0.03) over ``mask`` pixels; the
    window statistics use only masked pixels (normalised convolution), so the sky never enters."""
    m = mask.astype(np.float64)
    a, b = np.where(mask, a, 0.0).astype(np.float64), np.where(mask, b, 0.0).astype(np.float64)
    w = np.maximum(_gauss_blur(m), 1e-12)

    def mean(x):
        return _gauss_blur(x * m) / w
    mu_a, mu_b = mean(a), mean(b)
    var_a = np.maximum(mean(a * a) - mu_a ** 2, 0.0)
    var_b = np.maximum(mean(b * b) - mu_b ** 2, 0.0)
    cov = mean(a * b) - mu_a * mu_b
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (var_a + var_b + c2))
    return float(s[mask].mean())


# -- one view -----------------------------------------------------------------------------------
def _scenes(quick: bool):
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    presets, sizes, elevations = QUICK if quick else (PRESETS, SIZES, ELEVATIONS)
    if AUSTRIA_DEM.exists():
        from shaderkit.renderer.terrain.dem import read_geotiff

        dem = read_geotiff(AUSTRIA_DEM)
    else:
        from shaderkit.renderer.scene.presets import DEFAULT_PRESET
        from shaderkit.renderer.terrain.dem import load_jacksboro

        note(f"bench effects: {AUSTRIA_DEM} not found: using the embedded DEM")
        dem, presets = load_jacksboro(), (DEFAULT_PRESET,)
    return dem, DemTileSource(dem), presets, sizes, elevations


def _light(elevation: float) -> tuple:
    from shaderkit.renderer.scene.sun import light_direction

    return tuple(float(v) for v in light_direction(SUN_AZIMUTH, 90.0 - elevation)) + (0.0,)


def _view(pipeline, camera, dem, size, reps, elevations, cache, log):
    from shaderkit.renderer.gpu.compact_gbuffer import BYTES_PER_PIXEL, reconstruct_positions
    from shaderkit.renderer.reference import groundtruth as gt
    from shaderkit.renderer.scene.settings import RenderSettings

    lattice_step = 4 * max(1, size[0] // 640)
    base = RenderSettings(sun_light_dir=_light(30.0))
    pipeline.render(camera, base)  # warm-up: the compact G-buffer's timing below renders it again
    plain = pipeline.render(camera, base)
    tick(2)
    pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    normals = pipeline.targets.gbuffer.read_all("normal")
    lattice = np.zeros(pos.shape[:2], bool)
    lattice[lattice_step // 2::lattice_step, lattice_step // 2::lattice_step] = True
    terrain = (pos[..., 3] > 0) & lattice & (np.hypot(pos[..., 0], pos[..., 1]) < 0.9 * HF_HALF_EXTENT)
    sub = (slice(lattice_step // 2, None, lattice_step),) * 2
    lat, lon = (float(v) for v in camera.lat_lon_alt()[:2])
    hf = gt.Heightfield.from_dem(dem, lat, lon, HF_HALF_EXTENT)
    world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
    view_key = [camera, lattice_step, world[terrain]]
    radius = gt.ssao_radius(pos[..., 3])

    def truth(sun):
        def compute():
            t = gt.per_pixel(hf, world, None, terrain, sun=sun, radius=None if sun else radius,
                             directions=AO_DIRECTIONS)
            return {"shadow" if sun else "ao": (t.shadow if sun else t.ao)}
        return cache.get_or_compute(hf.fingerprint(), view_key, sun, "dist/10+20" if sun is None else None,
                                    AO_DIRECTIONS, compute)
    t0 = time.perf_counter()
    log("AO ground truth")
    ao_truth = truth(None)["ao"]
    tick()
    out = {"terrain_pixels": int(terrain.sum()), "lattice": lattice_step, "heightfield": hf.name}

    ao_rows = []
    for label, kw in AO_RUNS.items():
        log(f"ao {label}")
        _, stages = _median_frames(pipeline, camera, base.replace(ssao=True, **kw), reps)
        ao = _read_ao(pipeline)
        err = ao[terrain] - ao_truth[terrain]
        ao_rows.append({"method": label, "settings": kw, "ssao_ms": stages.get("ssao", 0.0),
                        "rmse": float(np.sqrt(np.mean(err ** 2))), "mae": float(np.mean(np.abs(err))),
                        "ssim": masked_ssim(ao[sub], ao_truth[sub], terrain[sub])})
    for row in ao_rows:
        row["time_ratio"] = row["ssao_ms"] / ao_rows[0]["ssao_ms"]
    out["ao"] = ao_rows

    view_depth = -(pos[..., :3] @ camera.view_rotation()[:3, :3].T)[..., 2]
    out["shadows"] = []
    for elevation in elevations:
        log(f"sun {elevation:g} deg: ground truth")
        lit_settings = base.replace(sun_light_dir=_light(elevation))
        lit_frame, lit_stages = _median_frames(pipeline, camera, lit_settings, reps)
        lit = lit_frame.image.astype(np.float64).sum(-1)
        dark = pipeline.render(camera, lit_settings.replace(conf={"sun_light": (1.0, 1.0, 1.0, 0.0)})).image
        span = lit - dark.astype(np.float64).sum(-1)
        usable = terrain & (span > 30)
        true_shadow = truth((SUN_AZIMUTH, elevation))["shadow"] > 0.5
        tick(2)
        rows = []
        for label, kw in SHADOW_RUNS.items():
            log(f"sun {elevation:g} deg: {label}")
            s = lit_settings.replace(**kw)
            rebuild = (lambda: setattr(pipeline.heightmap, "_key", None)) if kw.get("raymarch_shadows") else None
            frame, stages = _median_frames(pipeline, camera, s, reps, before=rebuild)
            shadowed = (lit - frame.image.astype(np.float64).sum(-1)) > 0.5 * span
            wrong = (shadowed != true_shadow) & usable
            n = max(int(usable.sum()), 1)
            by_distance = []
            for lo, hi in zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:]):
                band = usable & (view_depth >= lo) & (view_depth < hi)
                by_distance.append([lo, hi, int(band.sum()), float(wrong[band].mean()) if band.any() else None])
            cost = stages.get("shadows", 0.0) + stages["compose"] - lit_stages["compose"]
            rows.append({"method": label, "settings": kw, "elevation": elevation, "cost_ms": cost,
                         "shadows_ms": stages.get("shadows", 0.0), "compose_extra_ms": stages["compose"] - lit_stages["compose"],
                         "cascades_drawn": frame.stats.cascades_drawn, "pixels": n,
                         "misclassified": float(wrong.sum() / n),
                         "false_lit": float((wrong & true_shadow).sum() / n),
                         "false_shadow": float((wrong & ~true_shadow).sum() / n),
                         "by_view_depth": by_distance})
        for row in rows:
            row["time_ratio"] = row["cost_ms"] / rows[0]["cost_ms"]
        out["shadows"].append({"elevation": elevation, "usable_pixels": int(usable.sum()),
                               "shadowed_fraction": float(true_shadow[usable].mean()) if usable.any() else 0.0,
                               "methods": rows})
    out["ground_truth_seconds"] = time.perf_counter() - t0  # includes the renders; cache hits make it small

    log("compact G-buffer")
    compact_settings = base.replace(compact_gbuffer=True)
    plain_stages, c_stages = _interleaved_stages(pipeline, camera, base, compact_settings, 2 * reps)
    compact = pipeline.render(camera, compact_settings)
    tick()
    rebuilt = reconstruct_positions(camera, pipeline.targets.gbuffer.read_depth())
    # where the two depth tests kept different surfaces (a curtain or an overlapping tile at a
    # seam: the normals differ) the positions differ by construction; the error is measured
    # where both kept the same one
    same_surface = (normals == pipeline.targets.gbuffer.read_all("normal")).all(-1)
    terrain_both = (pos[..., 3] > 0) & (rebuilt[..., 3] > 0)
    both = terrain_both & same_surface
    metres = np.linalg.norm(rebuilt[..., :3] - pos[..., :3], axis=-1)[both]
    rel = metres / pos[..., 3][both]
    g_plain, g_compact = (plain_stages["geometry"] + plain_stages["compose"], c_stages["geometry"] + c_stages["compose"])
    out["gbuffer"] = {"bytes_per_pixel": BYTES_PER_PIXEL, "geometry_compose_ms": [g_plain, g_compact],
                      "time_ratio": g_compact / g_plain, "max_error_m": float(metres.max()),
                      "max_relative_error": float(rel.max()), "median_relative_error": float(np.median(rel)),
                      "p999_relative_error": float(np.quantile(rel, 0.999)),
                      "other_surface_pixels": float((terrain_both & ~same_surface).sum() / max(terrain_both.sum(), 1)),
                      "pixels_differing_gt2": float((np.abs(compact.image.astype(int) - plain.image) > 2).any(-1).mean())}
    return out


def _interleaved_stages(pipeline, camera, a, b, reps):
    """Median stage times of settings ``a`` and ``b`` rendered alternately (after one warm-up
    each), so that load on a shared machine hits both alike."""
    pipeline.render(camera, a)
    pipeline.render(camera, b)
    tick(2)
    frames = {0: [], 1: []}
    for _ in range(reps):
        for i, s in enumerate((a, b)):
            frames[i].append(pipeline.render(camera, s).stats.stages_ms)
            tick()
    return tuple({k: statistics.median(f.get(k, 0.0) for f in fs) for k in fs[-1]} for fs in frames.values())


def view_steps(reps: int, elevations) -> int:
    """The ticks of ``_view``: frames (a warm-up + ``reps`` per configuration), ground truths."""
    per_elevation = (1 + len(SHADOW_RUNS)) * (reps + 1) + 2       # + the dark frame, the truth
    return 3 + len(AO_RUNS) * (reps + 1) + len(elevations) * per_elevation + 2 + 4 * reps + 1


# -- summary and plot ---------------------------------------------------------------------------
def summarise(views: list[dict]) -> dict:
    ao, sh = {}, {}
    for v in views:
        for r in v["ao"]:
            ao.setdefault(r["method"], []).append(r)
        for e in v["shadows"]:
            for r in e["methods"]:
                sh.setdefault(r["method"], []).append(r)

    def med(rows, k):
        vals = [r[k] for r in rows if r[k] is not None]
        return statistics.median(vals) if vals else None
    out = {"ao": [{"method": m, "time_ratio": med(r, "time_ratio"), "rmse": statistics.mean(x["rmse"] for x in r),
                   "ssim": statistics.mean(x["ssim"] for x in r)} for m, r in ao.items()],
           "shadows": []}
    for m, rows in sh.items():
        hi = [r for r in rows if r["elevation"] >= 10.0]
        out["shadows"].append({"method": m, "time_ratio": med(rows, "time_ratio"),
                               "misclassified": statistics.mean(r["misclassified"] for r in rows),
                               "misclassified_ge10": statistics.mean(r["misclassified"] for r in hi) if hi else None,
                               "worst_ge10": max((r["misclassified"] for r in hi), default=None),
                               "false_lit": statistics.mean(r["false_lit"] for r in rows),
                               "false_shadow": statistics.mean(r["false_shadow"] for r in rows)})
    base_rmse = next(a["rmse"] for a in out["ao"] if a["method"] == BASELINE_AO)
    out["ao_target_met"] = [a["method"] for a in out["ao"] if a["time_ratio"] <= 0.25 and a["rmse"] <= base_rmse]
    base = next(s for s in out["shadows"] if s["method"] == BASELINE_SHADOW)
    out["shadow_pareto_beats_original"] = [s["method"] for s in out["shadows"] if s["method"] != BASELINE_SHADOW
                                           and s["time_ratio"] < 1.0 and s["misclassified"] < base["misclassified"]]
    return out


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both coordinates (lower is better), by x."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def plot(views: list[dict], summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), dpi=80)
    panels = [("ao", "rmse", "AO: RMSE vs ground truth", lambda v: v["ao"]),
              ("shadows", "misclassified", "Shadows: misclassified terrain pixels (%)",
               lambda v: [r for e in v["shadows"] for r in e["methods"]])]
    for ax, (kind, key, title, rows_of) in zip(axes, panels):
        methods = [s["method"] for s in summary[kind]]
        colours = plt.cm.tab20(np.linspace(0, 1, max(len(methods), 2)))
        scale = 100.0 if kind == "shadows" else 1.0
        for colour, m in zip(colours, methods):
            pts = [(r["time_ratio"], r[key] * scale) for v in views for r in rows_of(v) if r["method"] == m]
            ax.scatter(*zip(*pts), s=12, color=colour, alpha=0.45, edgecolors="none")
            s = next(x for x in summary[kind] if x["method"] == m)
            ax.scatter([s["time_ratio"]], [s[key] * scale], s=60, color=colour, edgecolors="k", label=m, zorder=3)
        means = [(s["time_ratio"], s[key] * scale) for s in summary[kind]]
        front = [means[i] for i in pareto(means)]
        ax.plot(*zip(*front), "k--", lw=1.2, zorder=2, label="Pareto front (means)")
        ax.set_xscale("log")
        ax.set_xlabel(f"time / {BASELINE_AO if kind == 'ao' else BASELINE_SHADOW}")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6.5, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


# -- main ---------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench effects", description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--quick", action="store_true", help="grossglockner, 640x360, elevations 5 and 30")
    parser.add_argument("--reps", type=int, default=3, help="timed frames per configuration (median)")
    args = parser.parse_args(argv)
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.reference.groundtruth import GroundTruthCache
    from shaderkit.renderer.scene.presets import preset_camera

    started = time.perf_counter()
    dem, source, presets, sizes, elevations = _scenes(args.quick)
    cache = GroundTruthCache(CACHE)
    ctx = create_context()
    pipeline = Pipeline(ctx, source, profile=True)
    results = {"device": ctx.info["GL_RENDERER"], "reps": args.reps, "quick": args.quick,
               "sun_azimuth": SUN_AZIMUTH, "views": []}
    with steps("effects", len(presets) * len(sizes) * view_steps(args.reps, elevations) + 1):
        try:
            for preset in presets:
                for size in sizes:
                    def log(what, name=f"{preset} {size[0]}x{size[1]}"):
                        stage(f"{name} {what}")
                    view = _view(pipeline, preset_camera(preset, size), dem, size, args.reps, elevations, cache, log)
                    results["views"].append({"preset": preset, "size": f"{size[0]}x{size[1]}", **view})
        finally:
            pipeline.release()
            ctx.release()
        stage("summary and plot")
        results["summary"] = summarise(results["views"])
        plot(results["views"], results["summary"], PLOT)
        shutil.copyfile(PLOT, PLOT_COPY)
        tick()
    results["seconds"] = time.perf_counter() - started
    save_results("effects", results)
    if args.json:
        print(json.dumps(results))
    else:
        _print(results)
    return 0


def _print(r: dict) -> None:
    p = print
    p(f"Effects on {r['device']}: sun azimuth {r['sun_azimuth']}, median of {r['reps']}, {r['seconds']:.0f} s")
    for v in r["views"]:
        p(f"\n{v['preset']} {v['size']}: {v['terrain_pixels']} terrain lattice pixels (every {v['lattice']}th)")
        p(f"{'AO variant':<30} {'ms':>7} {'time':>6} {'RMSE':>6} {'SSIM':>6}")
        for a in v["ao"]:
            p(f"{a['method']:<30} {a['ssao_ms']:7.1f} {a['time_ratio']:6.2f} {a['rmse']:6.3f} {a['ssim']:6.3f}")
        for e in v["shadows"]:
            p(f"  sun {e['elevation']:g} deg: {e['usable_pixels']} sun-facing pixels, {e['shadowed_fraction']:.1%} shadowed")
            p(f"  {'shadow method':<26} {'ms':>7} {'time':>6} {'wrong':>7} {'f.lit':>6} {'f.shad':>6} {'casc':>4}")
            for s in e["methods"]:
                p(f"  {s['method']:<26} {s['cost_ms']:7.1f} {s['time_ratio']:6.2f} {s['misclassified']:7.2%} "
                  f"{s['false_lit']:6.2%} {s['false_shadow']:6.2%} {s['cascades_drawn']:4}")
        g = v["gbuffer"]
        p(f"  compact G-buffer: {g['bytes_per_pixel']['compact']} vs {g['bytes_per_pixel']['original']} B/px, "
          f"geometry+compose x{g['time_ratio']:.2f}, max error {g['max_error_m']:.2f} m "
          f"(relative median {g['median_relative_error']:.1e}, max {g['max_relative_error']:.1e}; "
          f"{g['other_surface_pixels']:.3%} of pixels kept another surface)")
    s = r["summary"]
    p("\nsummary (time: median ratio; errors: means over views)")
    for a in s["ao"]:
        p(f"  {a['method']:<30} time {a['time_ratio']:5.2f} RMSE {a['rmse']:.3f} SSIM {a['ssim']:.3f}")
    for x in s["shadows"]:
        ge = "-" if x["misclassified_ge10"] is None else f"{x['misclassified_ge10']:.2%}"
        p(f"  {x['method']:<30} time {x['time_ratio']:5.2f} wrong {x['misclassified']:.2%} (>= 10 deg: {ge})")
    p(f"AO target (<= 1/4 time, RMSE <= baseline): {', '.join(s['ao_target_met']) or 'none'}")
    p(f"shadow methods Pareto-beating the original CSM: {', '.join(s['shadow_pareto_beats_original']) or 'none'}")
    p(f"plot: {PLOT} (copied to {PLOT_COPY})")


if __name__ == "__main__":
    sys.exit(main())
