"""``cli.py bench sun``: speed against error for the sun algorithms, in one run.

Random instants 2000-2050 (UTC) at random places, seeded.  The reference is pvlib's
``solarposition.spa_python`` (NREL SPA, numpy) with the same delta T as ours; each row gives
instants per second (best of repeats) and the sun direction's max / mean angle to the
reference.  Geometric rows compare the topocentric geometric zenith; the apparent row adds
refraction on both sides.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from benchmarks import save_results, stage, steps, tick
from shaderkit.renderer.reference.solar import direction_error_deg, pvlib_reference, random_cases


def _best_rate(fn, n: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
        tick()
    return n / best


def step_count(repeats: int) -> int:
    """The ticks of ``measure``: the reference, then every timed repeat."""
    return 1 + 2 * repeats + max(1, repeats - 1)


def measure(n: int = 100_000, repeats: int = 3, seed: int = 0) -> dict:
    import pvlib

    from shaderkit.renderer.scene.sun import delta_t_seconds, refraction, spa_angles, suncalc_angles

    t, lat, lon = random_cases(n, seed)
    dt = delta_t_seconds(t)
    stage("reference (pvlib)")
    ref = pvlib_reference(t, lat, lon, dt)
    tick()
    ref_az, ref_zen, ref_app = (ref[k].to_numpy() for k in ("azimuth", "zenith", "apparent_zenith"))
    rows = {}

    def row(name, rate, err):
        rows[name] = {"instants_per_s": rate, "max_error_deg": float(err.max()),
                      "mean_error_deg": float(err.mean())}

    stage("suncalc")
    az, zen = suncalc_angles(t, lat, lon)
    row("suncalc (original)", _best_rate(lambda: suncalc_angles(t, lat, lon), n, repeats),
        direction_error_deg(az, zen, ref_az, ref_zen))
    stage("spa")
    az, zen = spa_angles(t, lat, lon, delta_t=dt)
    row("spa (ours, truncated)", _best_rate(lambda: spa_angles(t, lat, lon, delta_t=dt), n, repeats),
        direction_error_deg(az, zen, ref_az, ref_zen))
    app = zen - refraction(90.0 - zen)
    rows["spa (ours, truncated) apparent"] = {
        "instants_per_s": None, **{k: float(f(direction_error_deg(az, app, ref_az, ref_app)))
                                   for k, f in (("max_error_deg", np.max), ("mean_error_deg", np.mean))}}
    stage("pvlib")
    row("pvlib spa_python (numpy)", _best_rate(lambda: pvlib_reference(t, lat, lon, dt), n,
                                               max(1, repeats - 1)), np.zeros(1))
    return {"instants": n, "seed": seed, "years": [2000, 2050], "pvlib": pvlib.__version__,
            "reference": "pvlib.solarposition.spa_python, same delta T", "rows": rows}


def render_table(res: dict) -> str:
    lines = [f"{res['instants']} random instants 2000-2050, random places; reference "
             f"{res['reference']} (pvlib {res['pvlib']})",
             f"{'algorithm':<34}{'instants/s':>14}{'max err deg':>14}{'mean err deg':>14}"]
    for name, r in res["rows"].items():
        rate = f"{r['instants_per_s']:.3g}" if r["instants_per_s"] else "-"
        lines.append(f"{name:<34}{rate:>14}{r['max_error_deg']:>14.2e}{r['mean_error_deg']:>14.2e}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench sun")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--instants", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        import pvlib  # noqa: F401  (the reference; a test extra, not a runtime dependency)
    except ImportError:
        print("shaderkit bench sun: pvlib is needed for the reference (pip install pvlib)",
              file=sys.stderr)
        return 2
    with steps("sun", step_count(args.repeats)):
        res = measure(args.instants, args.repeats, args.seed)
    save_results("sun", res)
    print(json.dumps(res) if args.json else render_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
