"""``cli.py bench tiles``: the tile pyramid builder's speed, single process against parallel, in one
run, and the peak memory of rendering a 20,000 x 20,000 DEM through rasterio.

* pyramid: ``build_pyramid`` of one DEM (default ../shared/data/austria_dem_wgs84.tif, else a
  generated 4,000^2 UTM DEM) into fresh folders, ``--jobs 1`` then ``--jobs N``, ``--repeat``
  pairs, each build in a fresh process of its own; medians of tiles/s and MB/s of PNG written, the
  CPU seconds of each build (helpers included), the CPUs the rest of the machine kept busy
  meanwhile (/proc/stat: the competition on a shared machine, which the load average overstates),
  the quietest pair, and that both folders hold the same files (byte for byte);
* break-even (``--break-even``): the same with every helper started (``min_tiles_per_helper=1``)
  on zoom-11 strips of 90 to 1,300 tiles, up to 4 pairs a strip until one runs with the rest of
  the machine below 0.2 CPUs: where helpers start to pay (pyramid.MIN_TILES_PER_HELPER);
* large (``--large``): writes ``smooth_heights`` as a tiled deflate GeoTIFF of SIZE^2 cells (default
  20,000^2, 10 m, UTM 33N, block by block) unless ``--large-dem FILE`` exists, then runs
  ``cli.py render --dem FILE --preset grossglockner`` in a subprocess and reports its peak RSS
  (ru_maxrss of the child), wall time and tile count.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import python_child, run_apart, save_results, stage, steps, tick

ROOT = Path(__file__).resolve().parents[1]
AUSTRIA = ROOT.parent / "shared" / "data" / "austria_dem_wgs84.tif"


def _same_files(a: Path, b: Path) -> bool:
    fa = sorted(p.relative_to(a) for p in a.glob("*/*/*.png"))
    fb = sorted(p.relative_to(b) for p in b.glob("*/*/*.png"))
    return fa == fb and all((a / p).read_bytes() == (b / p).read_bytes() for p in fa)


def _busy_cpu_s() -> float | None:
    """CPU seconds the whole machine has been busy (/proc/stat), None where there is none."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def build(dem: str, out: str, zooms, jobs: int, bounds=None, min_tiles_per_helper=None) -> dict:
    """``build_pyramid``'s summary, the wall time of the call (``wall_s``), the CPU time of this
    process and its helpers (``cpu_s``) and the CPUs the rest of the machine kept busy meanwhile
    (``others_cpus``: the load we competed with, from /proc/stat)."""
    from shaderkit.renderer.terrain.geo import Bounds
    from shaderkit.renderer.terrain.pyramid import build_pyramid, summary_json

    extra = {"bounds": Bounds(*bounds)} if bounds else {}
    if min_tiles_per_helper:
        extra["min_tiles_per_helper"] = min_tiles_per_helper
    busy0, cpu0, t0 = _busy_cpu_s(), _own_cpu_s(), time.perf_counter()
    s = summary_json(build_pyramid(dem, out, zooms=tuple(zooms), jobs=jobs, progress=False, **extra))
    wall, cpu = time.perf_counter() - t0, _own_cpu_s() - cpu0
    others = None if busy0 is None else max((_busy_cpu_s() - busy0 - cpu) / wall, 0.0)
    return {**s, "wall_s": wall, "cpu_s": cpu, "others_cpus": others}


def _build(dem: Path, out: Path, zooms, jobs: int, bounds=None, min_tiles_per_helper=None) -> dict:
    """``build`` in a fresh process of its own (``run_apart``: a Ctrl-C then ends the helpers
    without their tracebacks), for 1 job as for N: both start alike and are scheduled alike (with
    autogroup scheduling a session shares the CPUs with other sessions as one); timed inside."""
    code = ("import json, sys; from benchmarks.tiles_bench import build; "
            "print(json.dumps(build(*json.loads(sys.argv[1]))))")
    args = [str(dem), str(out), list(zooms), jobs, list(bounds) if bounds else None, min_tiles_per_helper]
    return json.loads(run_apart(code, json.dumps(args)))


def _median(values):
    return statistics.median(values) if values else None


def _row(runs: list[dict]) -> dict:
    s = min(runs, key=lambda r: r["seconds"])
    seconds = [r["seconds"] for r in runs]
    med = _median(seconds)
    return {"tiles": s["written"], "nodata": s["nodata"], "processes": s.get("processes", s["jobs"]),
            "seconds": round(med, 3), "best_seconds": round(min(seconds), 3),
            "all_seconds": [round(v, 3) for v in seconds],
            "tiles_per_s": round(s["written"] / med, 1) if med else 0.0,
            "mb_per_s": round(s["bytes"] / 1e6 / med, 3) if med else 0.0, "bytes": s["bytes"],
            "cpu_s": round(_median([r["cpu_s"] for r in runs]), 3),
            "others_cpus": [None if r["others_cpus"] is None else round(r["others_cpus"], 2) for r in runs]}


QUIET_CPUS = 0.2  # a pair "on a quiet machine": the rest of it kept fewer CPUs busy than this


def _noise(pair: dict) -> float:
    return max(r["others_cpus"] or 0.0 for r in pair.values())


def _pairs(dem: Path, jobs: int, zooms, work: Path, name: str, tries: int, bounds=None,
           min_tiles_per_helper=None, stop_when_quiet=False) -> list[dict]:
    """Up to ``tries`` pairs of builds, 1 job then N, in fresh folders (the last pair's stay)."""
    pairs = []
    for i in range(tries):
        pair = {}
        for n in (1, jobs):
            stage(f"{name}, {n} job(s), run {i + 1}")
            out = work / f"{name}_j{n}"
            shutil.rmtree(out, ignore_errors=True)
            pair[n] = _build(dem, out, zooms, n, bounds, min_tiles_per_helper)
            tick()
        pairs.append(pair)
        if stop_when_quiet and _noise(pair) < QUIET_CPUS:
            tick(2 * (tries - i - 1))   # the pairs not needed: the bar's total counted them
            break
    return pairs


def _quietest(pairs: list[dict], jobs: int) -> dict:
    """The pair the rest of the machine disturbed least (a shared machine: the others' jobs come
    and go, and with autogroup scheduling they take a session's share whatever it runs)."""
    pair = min(pairs, key=_noise)
    one, many = pair[1]["seconds"], pair[jobs]["seconds"]
    return {"tiles": pair[1]["written"], "jobs_1_s": round(one, 3), f"jobs_{jobs}_s": round(many, 3),
            "ratio": round(one / max(many, 1e-9), 2), "others_cpus": round(_noise(pair), 2),
            "pairs_tried": len(pairs)}


def pyramid(dem: Path, jobs: int, zooms, work: Path, repeat: int = 2) -> dict:
    """jobs 1 and jobs N alternately, ``repeat`` times each, in fresh folders: medians, and the
    quietest pair."""
    pairs = _pairs(dem, jobs, zooms, work, "tiles", repeat)
    rows = {f"jobs_{n}": _row([p[n] for p in pairs]) for n in (1, jobs)}
    rows["quietest_pair"] = _quietest(pairs, jobs)
    stage("pyramid, resumed")
    again = _build(dem, work / f"tiles_j{jobs}", zooms, jobs)   # the no-data tiles are tried again
    tick()
    rows["resume_seconds"] = round(again["wall_s"], 3)
    rows["resume_written"] = again["written"]
    rows["identical"] = _same_files(work / "tiles_j1", work / f"tiles_j{jobs}")
    rows["speedup"] = round(rows["jobs_1"]["seconds"] / max(rows[f"jobs_{jobs}"]["seconds"], 1e-9), 2)
    return rows


# zoom-11 strips of the DEM, west to east: ~90 to ~1,300 tiles (Austria)
BREAK_EVEN_FRACTIONS = (0.05, 0.1, 0.2, 0.28, 0.35, 0.5, 1.0)
BREAK_EVEN_TRIES = 4  # pairs per strip at most, until one runs on a quiet machine


def break_even(dem: Path, jobs: int, work: Path) -> list[dict]:
    """Where helpers start to pay: jobs 1 against jobs N with every helper started
    (min_tiles_per_helper=1) on growing builds, the quietest pair of each; ratio > 1: helpers win."""
    from shaderkit.renderer.terrain.raster import open_raster_dem

    if dem.suffix.lower() == ".npz":
        return []
    source = open_raster_dem(dem)
    w, s, e, n = source.dem.west, source.dem.south, source.dem.east, source.dem.north
    source.close()
    rows = []
    for frac in BREAK_EVEN_FRACTIONS:
        pairs = _pairs(dem, jobs, (11, 11), work, f"strip{frac}", BREAK_EVEN_TRIES,
                       (w, s, w + (e - w) * frac, n), 1, stop_when_quiet=True)
        rows.append({"strip": frac, **_quietest(pairs, jobs)})
    return rows


def large(path: Path, size: int, work: Path) -> dict:
    from shaderkit.renderer.terrain.raster import write_smooth_dem

    out = {"dem": str(path), "size": size}
    if not path.exists():
        stage(f"writing a {size}^2 DEM")
        t0 = time.perf_counter()
        write_smooth_dem(path, size=size, cell=200000.0 / size)
        out["write_seconds"] = round(time.perf_counter() - t0, 1)
    tick()
    out["file_mb"] = round(path.stat().st_size / 1e6, 1)
    # a fresh parent process: ru_maxrss of its children is the render's alone (not the pyramid's workers)
    measure = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
    stage("render of the large DEM")
    t0 = time.perf_counter()
    proc = subprocess.run(python_child(measure) + [sys.executable, str(ROOT / "cli.py"), "render",
                           "--dem", str(path), "--preset", "grossglockner", "--size", "640x360",
                           "--out", str(work / "large.png")], check=False, capture_output=True, text=True,
                          cwd=work)
    out["render_seconds"] = round(time.perf_counter() - t0, 1)
    tick()
    lines = proc.stdout.strip().splitlines()
    out["peak_rss_mb"] = round(int(lines[-1]) / 1024.0, 1) if lines else None
    out["returncode"] = proc.returncode
    out["stderr_tail"] = proc.stderr.strip().splitlines()[-3:]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench tiles", description=__doc__.split("\n")[0])
    parser.add_argument("--dem", default=None, help="DEM for the pyramid (default: the Austria DEM)")
    parser.add_argument("--zoom", default="0-11", metavar="MIN-MAX")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--repeat", type=int, default=2, help="runs of each (alternating); medians")
    parser.add_argument("--break-even", action="store_true",
                        help="also jobs 1 vs N, every helper started, on zoom-11 strips of growing size")
    parser.add_argument("--large", action="store_true", help="also the 20k x 20k render memory run")
    parser.add_argument("--large-size", type=int, default=20000)
    parser.add_argument("--large-dem", default=None, help="reuse (or write here) the large DEM")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    from shaderkit.renderer.terrain import pyramid as pyramid_module
    from shaderkit.renderer.terrain.raster import write_smooth_dem

    repeat = max(args.repeat, 1)
    work = Path(tempfile.mkdtemp(prefix="tiles_bench_"))
    dem = Path(args.dem) if args.dem else AUSTRIA
    # coarse steps: the generated DEM, each pyramid build (1 job, N jobs, resumed), the break-even
    # builds, the large run's DEM and render (build_pyramid reports no progress while the bench runs)
    total = ((0 if dem.exists() else 1) + 2 * repeat + 1 + (2 if args.large else 0)
             + (2 * BREAK_EVEN_TRIES * len(BREAK_EVEN_FRACTIONS) if args.break_even else 0))
    try:
        with steps("tiles", total, "step"):
            if not dem.exists():
                stage("writing a 4000^2 DEM")
                dem = write_smooth_dem(work / "medium.tif", size=4000, cell=50.0)
                tick()
            figures = {"dem": str(dem), "zoom": args.zoom, "cpus": os.cpu_count(),
                       "min_tiles_per_helper": getattr(pyramid_module, "MIN_TILES_PER_HELPER", None),
                       "load_before": [round(v, 2) for v in os.getloadavg()],
                       "pyramid": pyramid(dem, args.jobs, pyramid_module.parse_zoom_range(args.zoom), work,
                                          repeat)}
            if args.break_even:
                figures["break_even"] = break_even(dem, args.jobs, work)
            figures["load_after"] = [round(v, 2) for v in os.getloadavg()]
            if args.large:
                path = Path(args.large_dem) if args.large_dem else work / "large.tif"
                figures["large"] = large(path, args.large_size, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    save_results("tiles", figures)
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    _print(figures, args.jobs, args.zoom)
    return 0


def _print(figures: dict, jobs: int, zoom: str) -> None:
    p = figures["pyramid"]
    print(f"pyramid of {figures['dem']} zoom {zoom} ({figures['cpus']} CPUs), load average "
          f"{figures['load_before']} before, {figures['load_after']} after:")
    for key in ("jobs_1", f"jobs_{jobs}"):
        r = p[key]
        print(f"  {key:<8} {r['tiles']:>6} tiles  {r['seconds']:>7.2f} s (median of {r['all_seconds']})  "
              f"{r['tiles_per_s']:>7.1f} tiles/s  {r['mb_per_s']:>5.2f} MB/s  {r['processes']} process(es), "
              f"{r['cpu_s']:.2f} CPU s; other jobs kept {r['others_cpus']} CPUs busy")
    q = p["quietest_pair"]
    print(f"  speed-up {p['speedup']}x (medians); quietest pair: {q['jobs_1_s']:.2f} s / "
          f"{q[f'jobs_{jobs}_s']:.2f} s = {q['ratio']}x with others at <= {q['others_cpus']} CPUs")
    print(f"  identical files: {p['identical']}, resume: {p['resume_written']} written in "
          f"{p['resume_seconds']} s")
    for r in figures.get("break_even", []):
        print(f"  break-even, every helper started: {r['tiles']:>5} tiles  jobs 1 {r['jobs_1_s']:.2f} s  "
              f"jobs {jobs} {r[f'jobs_{jobs}_s']:.2f} s  ratio {r['ratio']:.2f}  (others <= "
              f"{r['others_cpus']} CPUs, pair {r['pairs_tried']} of {BREAK_EVEN_TRIES})")
    if "large" in figures:
        g = figures["large"]
        print(f"large DEM {g['size']}^2 ({g['file_mb']} MB): render {g['render_seconds']} s, peak RSS "
              f"{g['peak_rss_mb']} MB, exit {g['returncode']}")
