"""``cli.py bench variants``: resolve, hash and compile variant matrices; one leaf edit end to end.

``--project``: the project's whole matrix as the commands see it -- per program the full keys,
the reachable keys and their unique programs; time and peak RSS (each command its own child
process) of ``variants``, ``build`` and ``build --variants all``; bundle and manifest sizes;
next to the floor: each stage file preprocessed once per target, and the interpreter's start.

Two matrices: the project's own ``shaders/programs.toml`` (when it exists) and a generated
one of 1,000 variants (axes A x B x C = 10 x 10 x 10, where the fragment stage sees only A
and B, over the include corpus of the preprocess benchmark).  The baseline for resolving is
the naive way: preprocess every stage of every variant.  Counts (requested, unique,
compiled) stand next to every time, so equal times can be told from equal work.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from benchmarks import save_results
from benchmarks.corpus import write_corpus

GENERATED_MANIFEST = """\
targets = ["gl330"]
[axes.A]
values = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
[axes.B]
values = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
[axes.C]
values = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
[programs.bench]
vertex = "bench.vert"
fragment = "bench.frag"
axes = ["A", "B", "C"]
"""

FRAG = """\
#define FEATURE_A 1
#define QUALITY 2
#include "lib39.glsl"
#include "lib38.glsl"
#if A == 3 && B == 7
#include "extra.glsl"
#endif
out vec4 color;
void main() {
    float v = f39_0(0.5) + f38_0(0.25);
#if A > 4
    v *= 2.0;
#endif
#if A == 3 && B == 7
    v += extra(v);
#endif
    v += float(A) * 0.01 + float(B) * 0.001;
    color = vec4(v);
}
"""

EXTRA = "float extra(float x) { return x * 0.5; }\n"

VERT = "void main() { gl_Position = vec4(float(gl_VertexID), 0.0, 0.0, 1.0); }\n"


def _generated_project(folder: str) -> str:
    write_corpus(folder)
    for name, text in (("programs.toml", GENERATED_MANIFEST), ("bench.frag", FRAG), ("bench.vert", VERT),
                       ("extra.glsl", EXTRA)):
        with open(os.path.join(folder, name), "w") as fh:
            fh.write(text)
    return os.path.join(folder, "programs.toml")


def _compile_all(builds, ctx) -> tuple[int, float]:
    """Compile each unique program once on Mesa; (count, seconds)."""
    seen = {}
    for b in builds:
        seen.setdefault(b.program_hash, b)
    t0 = time.perf_counter()
    for b in seen.values():
        kw = {f"{'vertex' if s == 'vertex' else 'fragment'}_shader": u.text for s, u in b.units.items()}
        ctx.program(**kw).release()
    return len(seen), time.perf_counter() - t0


def measure_matrix(manifest_path: str, ctx, leaves=()) -> dict:
    from shaderkit import Preprocessor
    from shaderkit.build import IncrementalBuilder
    from shaderkit.programs import load_manifest

    manifest = load_manifest(manifest_path)
    t0 = time.perf_counter()
    builder = IncrementalBuilder(manifest_path, variants="all")   # the whole generated matrix
    builds = builder.build()
    for b in builds.values():
        b.program_hash  # hashes are part of the build
    t_resolve = time.perf_counter() - t0
    programs = {b.program_hash for b in builds.values()}
    texts = {u.canonical_hash for b in builds.values() for u in b.units.values()}
    res = {"requested": len(builds), "unique_programs": len(programs), "unique_texts": len(texts),
           "preprocess_runs": len(builder.resolver.log), "resolve_and_hash_s": t_resolve}

    # baseline: every stage of every variant preprocessed and hashed, no projection, no memo
    pp = Preprocessor([manifest.root])
    naive_keys = [(k, t) for (k, t) in builds][: min(len(builds), 200)]
    t0 = time.perf_counter()
    for key, target in naive_keys:
        prog = manifest.programs[key.program]
        for stage in prog.stages:
            pp.preprocess(manifest.stage_path(prog, stage), defines=key.defines, target=target).canonical_hash
    per = (time.perf_counter() - t0) / len(naive_keys)
    res["naive_resolve_and_hash_s"] = per * len(builds)
    res["naive_extrapolated_from"] = len(naive_keys)
    res["speedup_vs_naive"] = res["naive_resolve_and_hash_s"] / t_resolve

    if ctx is not None:
        n, secs = _compile_all(builds.values(), ctx)
        res.update(compiled=n, compile_unique_s=secs)
    for label, leaf in leaves:
        with open(leaf) as fh:
            original = fh.read()
        try:
            with open(leaf, "w") as fh:
                fh.write(original.replace("0.5;", "0.625;", 1) if "0.5;" in original
                         else original + "\nconst float bench_edit = 1.0;\n")
            t0 = time.perf_counter()
            report = builder.rebuild([leaf])
            t_rebuild = time.perf_counter() - t0
            changed = [builder.builds[k] for k in builder.builds
                       if f"{k[0]}@{k[1]}" in set(report.recompile)]
            res[label] = {"file": os.path.relpath(leaf, manifest.root), "rebuild_s": t_rebuild,
                                "re_resolved": len([r for r in report.re_resolved if "axis scan" not in r]),
                                "axis_scans": len([r for r in report.re_resolved if "axis scan" in r]),
                                "variants_affected": len(report.recompile),
                                "programs_to_compile": len(report.programs)}
            if ctx is not None:
                n, secs = _compile_all(changed, ctx)
                res[label].update(compiled=n, compile_s=secs)
        finally:
            with open(leaf, "w") as fh:
                fh.write(original)
        builder.rebuild([leaf])  # back to a consistent state before the next measurement
    return res


TIME = "/usr/bin/time"


def _run_measured(args: list[str]) -> dict:
    """Run a command as a child: its wall time and its own peak RSS.  Through /usr/bin/time
    where it exists: a child forked from this (large) process would count its pages too."""
    timed = os.path.exists(TIME)
    if timed:
        fd, report = tempfile.mkstemp(prefix="shaderkit-time-")
        os.close(fd)
        args = [TIME, "-o", report, "-f", "%M", *args]
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode}): {err.decode()[-2000:]}")
    peak_kb = usage.ru_maxrss
    if timed:
        with open(report) as fh:
            peak_kb = int(fh.read().split()[-1])
        os.unlink(report)
    return {"s": wall, "peak_rss_mb": peak_kb / 1024}


def _tree_size(folder: str) -> dict:
    files = [os.path.join(d, f) for d, _, names in os.walk(folder) for f in names]
    return {"files": len(files), "bytes": sum(os.path.getsize(f) for f in files),
            "disk_bytes": sum(os.stat(f).st_blocks * 512 for f in files),
            "manifest_bytes": os.path.getsize(os.path.join(folder, "manifest.json"))}


def measure_project(root: str, tmp: str) -> dict:
    """The project's whole matrix: per program keys and programs; the commands as run."""
    from shaderkit import Preprocessor
    from shaderkit.matrix import Matrix, analyse_matrix
    from shaderkit.programs import load_manifest
    from shaderkit.variants import VariantResolver

    manifest = load_manifest(os.path.join(root, "programs.toml"))
    matrix = Matrix(VariantResolver(manifest))
    programs = {name: analyse_matrix(matrix, manifest.programs[name]).as_json()
                for name in sorted(manifest.programs)}
    # the floor: each distinct (stage file, target) preprocessed once, cold cache
    pp = Preprocessor([manifest.root])
    pairs = sorted({(manifest.stage_path(p, s), t) for p in manifest.programs.values() for s in p.stages
                    for t in manifest.targets})
    t0 = time.perf_counter()
    for path, target in pairs:
        pp.preprocess(path, target=target)
    floor = time.perf_counter() - t0
    cli = [sys.executable, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "cli.py")]
    commands = {"startup": [sys.executable, "-c", "import shaderkit.cli, shaderkit.matrix, tqdm"],
                "variants": cli + ["variants", "--root", root],
                "build_used": cli + ["build", "--root", root, "--out", os.path.join(tmp, "dist-used")],
                "build_all": cli + ["build", "--root", root, "--variants", "all",
                                    "--out", os.path.join(tmp, "dist-all")]}
    runs = {name: _run_measured(args) for name, args in commands.items()}
    return {"programs": programs, "stage_files_x_targets": len(pairs), "preprocess_each_once_s": floor,
            "runs": runs, "bundle_used": _tree_size(os.path.join(tmp, "dist-used")),
            "bundle_all": _tree_size(os.path.join(tmp, "dist-all"))}


def _report_project(p: dict) -> None:
    print("[project] per program (full matrix = constraints applied; reachable = --variants used):")
    print(f"  {'program':<16}{'full keys':>10}{'programs':>10}{'texts':>7}{'reachable':>10}{'programs':>10}")
    for name, r in p["programs"].items():
        print(f"  {name:<16}{r['requested']:>10}{r['unique']:>10}{r['unique_texts']:>7}{r['reachable']:>10}"
              f"{r['reachable_unique']:>10}")
    print("  (keys and programs summed over targets)")
    print(f"  floor: {p['stage_files_x_targets']} stage file x target preprocessed once each: "
          f"{p['preprocess_each_once_s'] * 1000:.0f} ms; interpreter + imports: {p['runs']['startup']['s']:.2f} s")
    for name in ("variants", "build_used", "build_all"):
        r = p["runs"][name]
        print(f"  {name:<12} {r['s']:6.2f} s  peak RSS {r['peak_rss_mb']:6.0f} MB")
    for name in ("bundle_used", "bundle_all"):
        b = p[name]
        print(f"  {name:<12} {b['files']} files, {b['bytes'] / 1e6:.2f} MB ({b['disk_bytes'] / 1e6:.2f} MB on disk), "
              f"manifest.json {b['manifest_bytes'] / 1e6:.2f} MB")


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench variants")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--root", default="shaders")
    parser.add_argument("--project", action="store_true",
                        help="also measure ROOT/programs.toml: per program keys and programs (full matrix "
                             "and reachable), time and peak RSS of variants and build (used, all) as run")
    args = parser.parse_args(argv)
    os.environ["MESA_SHADER_CACHE_DISABLE"] = "true"  # measure compiles, not Mesa's disk cache
    try:
        from shaderkit.gl import create_context
        ctx = create_context()
    except Exception as err:
        print(f"no GL context, compile times skipped: {err}", file=sys.stderr)
        ctx = None
    out = {}
    with tempfile.TemporaryDirectory(prefix="shaderkit-variants-") as tmp:
        _measure_all(out, tmp, ctx, args)
    return _report(out, args)


def _measure_all(out: dict, tmp: str, ctx, args) -> None:
    gen = _generated_project(tmp)
    folder = os.path.dirname(gen)
    out["generated_1000"] = measure_matrix(gen, ctx, [
        ("leaf_edit_shared", os.path.join(folder, "lib00.glsl")),   # in every fragment text
        ("leaf_edit_one_variant", os.path.join(folder, "extra.glsl"))])  # only under A == 3 && B == 7
    own = os.path.join(args.root, "programs.toml")
    if os.path.exists(own) and args.project:
        out["project"] = measure_project(args.root, tmp)


def _report(out: dict, args) -> int:
    g = out["generated_1000"]
    out["targets"] = {"resolve_1000<=0.5s": g["resolve_and_hash_s"] <= 0.5,
                      "leaf_edit_one_variant<=5ms": g["leaf_edit_one_variant"]["rebuild_s"] <= 0.005}
    if "project" in out:
        runs, full = out["project"]["runs"], out["project"]["bundle_all"]
        out["targets"].update({
            "variants<=5s": runs["variants"]["s"] <= 5, "variants<=500MB": runs["variants"]["peak_rss_mb"] <= 500,
            "build_used<=5s": runs["build_used"]["s"] <= 5, "build_all<=60s": runs["build_all"]["s"] <= 60,
            "build_all<=1GB": runs["build_all"]["peak_rss_mb"] <= 1024,
            "bundle_all<=50MB": full["disk_bytes"] <= 50e6, "manifest_all<=5MB": full["manifest_bytes"] <= 5e6})
    save_results("variants", out)
    if args.json:
        print(json.dumps(out))
        return 0
    for name, r in out.items():
        if name == "targets":
            continue
        if name == "project":
            _report_project(r)
            continue
        print(f"[{name}] requested {r['requested']}, unique programs {r['unique_programs']}, unique texts "
              f"{r['unique_texts']}, preprocess runs {r['preprocess_runs']}")
        print(f"  resolve+hash {r['resolve_and_hash_s'] * 1000:.1f} ms vs naive "
              f"{r['naive_resolve_and_hash_s'] * 1000:.1f} ms (x{r['speedup_vs_naive']:.1f})")
        if "compiled" in r:
            print(f"  Mesa compile+link of {r['compiled']} unique programs: {r['compile_unique_s'] * 1000:.1f} ms")
        for label in ("leaf_edit_shared", "leaf_edit_one_variant"):
            if label not in r:
                continue
            e = r[label]
            print(f"  {label} ({e['file']}): rebuild {e['rebuild_s'] * 1000:.2f} ms, re-resolved "
                  f"{e['re_resolved']} text(s) + {e['axis_scans']} axis scan(s), "
                  f"{e['programs_to_compile']} program(s) to compile"
                  + (f", compiled in {e['compile_s'] * 1000:.1f} ms" if "compile_s" in e else ""))
    print("targets: " + ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in out["targets"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
