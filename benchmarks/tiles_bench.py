"""``cli.py bench tiles``: the tile pyramid builder's speed, single process against parallel, in one
run, and the peak memory of rendering a 20,000 x 20,000 DEM through rasterio.

* pyramid: ``build_pyramid`` of one DEM (default ../shared/data/austria_dem_wgs84.tif, else a
  generated 4,000^2 UTM DEM) into two fresh folders, ``--jobs 1`` then ``--jobs N``; tiles/s and
  MB/s of PNG written, and that both folders hold the same files (byte for byte);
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


def build(dem: str, out: str, zooms, jobs: int) -> dict:
    """``build_pyramid``'s summary, and the wall time of the call (``wall_s``)."""
    from shaderkit.renderer.terrain.pyramid import build_pyramid, summary_json

    t0 = time.perf_counter()
    s = summary_json(build_pyramid(dem, out, zooms=tuple(zooms), jobs=jobs, progress=False))
    return {**s, "wall_s": time.perf_counter() - t0}


def _build(dem: Path, out: Path, zooms, jobs: int) -> dict:
    """``build`` here, or with workers in a process of its own (``run_apart``: a Ctrl-C then
    ends the workers without their tracebacks); timed inside the process that builds."""
    if jobs == 1:
        return build(str(dem), str(out), zooms, 1)
    code = ("import json, sys; from benchmarks.tiles_bench import build; "
            "print(json.dumps(build(*json.loads(sys.argv[1]))))")
    return json.loads(run_apart(code, json.dumps([str(dem), str(out), list(zooms), jobs])))


def pyramid(dem: Path, jobs: int, zooms, work: Path) -> dict:
    rows = {}
    for n in (1, jobs):
        stage(f"pyramid, {n} job(s)")
        out = work / f"tiles_j{n}"
        shutil.rmtree(out, ignore_errors=True)
        s = _build(dem, out, zooms, n)
        tick()
        rows[f"jobs_{n}"] = {"tiles": s["written"], "nodata": s["nodata"], "seconds": round(s["seconds"], 3),
                             "tiles_per_s": round(s["tiles_per_s"], 1), "mb_per_s": round(s["mb_per_s"], 3),
                             "bytes": s["bytes"]}
    stage("pyramid, resumed")
    again = _build(dem, work / f"tiles_j{jobs}", zooms, jobs)   # the no-data tiles are tried again
    tick()
    rows["resume_seconds"] = round(again["wall_s"], 3)
    rows["resume_written"] = again["written"]
    rows["identical"] = _same_files(work / "tiles_j1", work / f"tiles_j{jobs}")
    rows["speedup"] = round(rows[f"jobs_{jobs}"]["tiles_per_s"] / max(rows["jobs_1"]["tiles_per_s"], 1e-9), 2)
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
                           "--out", str(work / "large.png")], capture_output=True, text=True, cwd=work)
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
    parser.add_argument("--large", action="store_true", help="also the 20k x 20k render memory run")
    parser.add_argument("--large-size", type=int, default=20000)
    parser.add_argument("--large-dem", default=None, help="reuse (or write here) the large DEM")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    from shaderkit.renderer.terrain.pyramid import parse_zoom_range
    from shaderkit.renderer.terrain.raster import write_smooth_dem

    work = Path(tempfile.mkdtemp(prefix="tiles_bench_"))
    dem = Path(args.dem) if args.dem else AUSTRIA
    # coarse steps: the generated DEM, each pyramid build (1 job, N jobs, resumed), the large run's
    # DEM and render (build_pyramid reports no progress of its own while the bench runs it)
    try:
        with steps("tiles", (0 if dem.exists() else 1) + 3 + (2 if args.large else 0), "step"):
            if not dem.exists():
                stage("writing a 4000^2 DEM")
                dem = write_smooth_dem(work / "medium.tif", size=4000, cell=50.0)
                tick()
            figures = {"dem": str(dem), "zoom": args.zoom, "cpus": os.cpu_count(),
                       "pyramid": pyramid(dem, args.jobs, parse_zoom_range(args.zoom), work)}
            if args.large:
                path = Path(args.large_dem) if args.large_dem else work / "large.tif"
                figures["large"] = large(path, args.large_size, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    save_results("tiles", figures)
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    p = figures["pyramid"]
    print(f"pyramid of {figures['dem']} zoom {args.zoom} ({figures['cpus']} CPUs):")
    for key in ("jobs_1", f"jobs_{args.jobs}"):
        r = p[key]
        print(f"  {key:<8} {r['tiles']:>6} tiles  {r['seconds']:>7.2f} s  {r['tiles_per_s']:>8.1f} tiles/s  "
              f"{r['mb_per_s']:>6.2f} MB/s")
    print(f"  speed-up {p['speedup']}x, identical files: {p['identical']}, resume: "
          f"{p['resume_written']} written in {p['resume_seconds']} s")
    if "large" in figures:
        g = figures["large"]
        print(f"large DEM {g['size']}^2 ({g['file_mb']} MB): render {g['render_seconds']} s, peak RSS "
              f"{g['peak_rss_mb']} MB, exit {g['returncode']}")
    return 0
