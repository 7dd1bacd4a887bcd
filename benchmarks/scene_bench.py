"""``cli.py bench scene``: the sun's speed against its error, and the cost of the height lines.

Sun: per algorithm, one scalar call of ``sun_position`` (median of many) and the vectorised
rate over 100,000 random instants 2000-2050 at random places (best of repeats), against the
sun direction's max / mean angle to pvlib's ``spa_python`` (same delta T; needs pvlib).
Height lines: the embedded DEM's default view, frames rendered with ``finish()`` per stage;
median compose and frame times per HEIGHT_LINES variant, relative to no height lines.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

from benchmarks import save_results, stage, steps, tick
from shaderkit.renderer.reference.solar import direction_error_deg, pvlib_reference, random_cases

ALGORITHMS = ("suncalc", "spa")
VARIANTS = {"off": 0, "original": 1, "true metres": 2}


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def step_count(repeats: int, frames: int) -> int:
    """The ticks of a run: the reference, per algorithm its error and scalar calls and each
    vector repeat, pvlib's time; then every frame of the height lines."""
    return 1 + len(ALGORITHMS) * (2 + repeats) + 1 + len(VARIANTS) * (2 + frames)


def measure_sun(n: int, repeats: int, seed: int = 0) -> dict:
    from shaderkit.renderer.scene.sun import delta_t_seconds, sun_position

    t, lat, lon = random_cases(n, seed)
    when = np.asarray(t * 1e6, "datetime64[us]")
    dt = delta_t_seconds(t)
    stage("sun reference (pvlib)")
    ref = pvlib_reference(t, lat, lon, dt)
    tick()
    rows = {}
    for algorithm in ALGORITHMS:
        stage(f"sun {algorithm}")
        def vector():
            return sun_position(when, lat, lon, tz="UTC", algorithm=algorithm, delta_t=dt)

        def scalar():
            return sun_position("2023-11-20T08:00:00Z", 47.07, 12.69, algorithm=algorithm)

        pos = vector()
        err = direction_error_deg(pos.azimuth, pos.zenith, ref["azimuth"].to_numpy(), ref["zenith"].to_numpy())
        tick()
        vector_s = float("inf")
        for _ in range(repeats):
            vector_s = min(vector_s, _median_s(vector, 1))
            tick()
        scalar_s = _median_s(scalar, 200)
        tick()
        rows[algorithm] = {"scalar_call_us": scalar_s * 1e6,
                           "per_1e5_instants_ms": vector_s * 1e3 * 1e5 / n,
                           "max_error_deg": float(err.max()), "mean_error_deg": float(err.mean())}
    stage("sun pvlib")
    rows["pvlib spa_python (reference)"] = {
        "scalar_call_us": None, "max_error_deg": 0.0, "mean_error_deg": 0.0,
        "per_1e5_instants_ms": _median_s(lambda: pvlib_reference(t, lat, lon, dt), max(1, repeats - 1))
        * 1e3 * 1e5 / n}
    tick()
    return {"instants": n, "seed": seed, "rows": rows}


def measure_height_lines(frames: int, size=(480, 270)) -> dict:
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.presets import DEFAULT_PRESET, preset_camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.dem import load_jacksboro
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    ctx = create_context()
    pipeline = Pipeline(ctx, DemTileSource(load_jacksboro()), profile=True)
    camera = preset_camera(DEFAULT_PRESET, size)
    rows = {}
    try:
        for name, mode in VARIANTS.items():
            stage(f"height lines {name}")
            settings = RenderSettings(height_lines=mode)
            for _ in range(2):  # compile, upload
                pipeline.render(camera, settings)
                tick()
            compose, total = [], []
            for _ in range(frames):
                stats = pipeline.render(camera, settings).stats
                tick()
                compose.append(stats.stages_ms["compose"])
                total.append(stats.total_ms)
            rows[name] = {"compose_ms": statistics.median(compose), "frame_ms": statistics.median(total)}
    finally:
        pipeline.release()
        renderer = str(ctx.info.get("GL_RENDERER", "unknown"))
        ctx.release()
    for row in rows.values():
        row["compose_x_off"] = row["compose_ms"] / rows["off"]["compose_ms"]
        row["frame_x_off"] = row["frame_ms"] / rows["off"]["frame_ms"]
    return {"renderer": renderer, "size": list(size), "frames": frames, "rows": rows}


def render_table(res: dict) -> str:
    sun = res["sun"]
    lines = [f"sun: {sun['instants']} random instants 2000-2050, random places; error vs pvlib spa_python",
             f"{'algorithm':<30}{'scalar us':>11}{'ms / 1e5':>11}{'max err deg':>13}{'mean err deg':>14}"]
    for name, r in sun["rows"].items():
        scalar = f"{r['scalar_call_us']:.1f}" if r["scalar_call_us"] else "-"
        lines.append(f"{name:<30}{scalar:>11}{r['per_1e5_instants_ms']:>11.1f}"
                     f"{r['max_error_deg']:>13.2e}{r['mean_error_deg']:>14.2e}")
    hl = res["height_lines"]
    lines += ["", f"height lines: {hl['size'][0]}x{hl['size'][1]} default view, median of {hl['frames']} "
              f"frames on {hl['renderer']}",
              f"{'variant':<14}{'compose ms':>12}{'x off':>8}{'frame ms':>11}{'x off':>8}"]
    for name, r in hl["rows"].items():
        lines.append(f"{name:<14}{r['compose_ms']:>12.2f}{r['compose_x_off']:>8.2f}"
                     f"{r['frame_ms']:>11.2f}{r['frame_x_off']:>8.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench scene")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--instants", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=15)
    args = parser.parse_args(argv)
    if args.instants < 1 or args.repeats < 1 or args.frames < 1:
        print("shaderkit bench scene: --instants, --repeats and --frames must be >= 1", file=sys.stderr)
        return 2
    try:
        import pvlib  # noqa: F401  (the reference; a test extra, not a runtime dependency)
    except ImportError:
        print("shaderkit bench scene: pvlib is needed for the reference (pip install pvlib)", file=sys.stderr)
        return 2
    with steps("scene", step_count(args.repeats, args.frames)):
        res = {"sun": measure_sun(args.instants, args.repeats), "height_lines": measure_height_lines(args.frames)}
    save_results("scene", res)
    print(json.dumps(res) if args.json else render_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
