"""``cli.py bench variants``: resolve, hash and compile variant matrices; one leaf edit end to end.

``--project``: the project's whole matrix as the commands see it -- per program the full keys,
the reachable keys and their unique programs; time and peak RSS (each command its own child
process) of ``variants``, ``build``, ``build --variants all``, ``check`` (the stage files),
``check --variants used`` and ``check --variants all``; bundle and manifest sizes; next to the
floor: each stage file preprocessed once per target, and the interpreter's start.  Compile
throughput of ``check --variants all`` (programs per second, the count from check's own summary):
``--jobs 1`` and ``--jobs 2`` with ``--no-cache``, then twice with a fresh cache folder (the
first run fills it, the second is the cached rerun).  The whole matrix is ~16k unique programs
(minutes per run at ~25 programs/s per core), so by default these rows check a seeded sample of
``--check-keys`` keys of the full matrix, given to check as a ``--variants FILE``;
``--check-all`` checks the whole matrix (three compile passes and the rerun: tens of minutes).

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
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

from benchmarks import save_results, stage, steps, tick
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
    stage("generated: resolve and hash")
    t0 = time.perf_counter()
    builder = IncrementalBuilder(manifest_path, variants="all")   # the whole generated matrix
    builds = builder.build()
    for b in builds.values():
        b.program_hash  # hashes are part of the build
    t_resolve = time.perf_counter() - t0
    tick()
    programs = {b.program_hash for b in builds.values()}
    texts = {u.canonical_hash for b in builds.values() for u in b.units.values()}
    res = {"requested": len(builds), "unique_programs": len(programs), "unique_texts": len(texts),
           "preprocess_runs": len(builder.resolver.log), "resolve_and_hash_s": t_resolve}

    # baseline: every stage of every variant preprocessed and hashed, no projection, no memo
    stage("generated: naive baseline")
    pp = Preprocessor([manifest.root])
    naive_keys = [(k, t) for (k, t) in builds][: min(len(builds), 200)]
    t0 = time.perf_counter()
    for key, target in naive_keys:
        prog = manifest.programs[key.program]
        for stage_name in prog.stages:
            pp.preprocess(manifest.stage_path(prog, stage_name), defines=key.defines, target=target).canonical_hash
    per = (time.perf_counter() - t0) / len(naive_keys)
    res["naive_resolve_and_hash_s"] = per * len(builds)
    res["naive_extrapolated_from"] = len(naive_keys)
    res["speedup_vs_naive"] = res["naive_resolve_and_hash_s"] / t_resolve
    tick()

    if ctx is not None:
        stage("generated: Mesa compile")
        n, secs = _compile_all(builds.values(), ctx)
        res.update(compiled=n, compile_unique_s=secs)
        tick()
    for label, leaf in leaves:
        stage(f"generated: {label}")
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
        tick()
    return res


TIME = "/usr/bin/time"
CHECK_SUMMARY = re.compile(r"checked (\d+) text\(s\): (\d+) error\(s\), (\d+) warning\(s\)"
                           r"(?:\n  compiled (\d+) program\(s\)(?: on (\d+) worker\(s\))? in ([\d.]+) s"
                           r"(?: \(\d+/s\))?, (\d+) from cache)?")


def _tree_rss_kb(root: int) -> int:
    """Resident KB summed over ``root`` and its descendants now (shared pages count per process)."""
    parents: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(name))
    total, todo, page_kb = 0, [root], os.sysconf("SC_PAGE_SIZE") // 1024
    while todo:
        pid = todo.pop()
        todo += parents.get(pid, [])
        try:
            with open(f"/proc/{pid}/statm") as fh:
                total += int(fh.read().split()[1]) * page_kb
        except (OSError, IndexError, ValueError):
            pass
    return total


def _end_group(proc: subprocess.Popen) -> None:
    for sig, wait in ((signal.SIGINT, 0.5), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            pass


def _run_measured(args: list[str], ok_codes=(0,)) -> dict:
    """Run a command as a child: its wall time, its own peak RSS and its CPU seconds (user +
    system, the children it waited for included: check's workers).  Through /usr/bin/time
    where it exists: a child forked from this (large) process would count its pages too.
    Also the peak of the RSS summed over its process tree (workers included), sampled every
    0.25 s, and its stderr's last lines (``check``'s summary)."""
    timed = os.path.exists(TIME)
    if timed:
        fd, report = tempfile.mkstemp(prefix="shaderkit-time-")
        os.close(fd)
        args = [TIME, "-o", report, "-f", "%M %U %S", *args]
    t0 = time.perf_counter()
    # a session of its own: on Ctrl-C here its whole tree (check's workers too) gets one SIGINT
    # from us, whoever the terminal's reached, and a SIGKILL if it has not ended 0.5 s later
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    chunks: list[bytes] = []
    reader = threading.Thread(target=lambda: chunks.append(proc.stderr.read()), daemon=True)
    reader.start()
    tree_kb = 0
    try:
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            tree_kb = max(tree_kb, _tree_rss_kb(proc.pid))
            time.sleep(0.25)
    except BaseException:      # Ctrl-C (or an error here): the child goes too
        _end_group(proc)
        raise
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    reader.join(10)
    err = b"".join(chunks).decode(errors="replace")
    if proc.returncode not in ok_codes:
        raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode}): {err[-2000:]}")
    peak_kb, cpu = usage.ru_maxrss, usage.ru_utime + usage.ru_stime
    if timed:
        with open(report) as fh:
            kb, user, system = fh.read().split()[-3:]
        peak_kb, cpu = int(kb), float(user) + float(system)
        os.unlink(report)
    return {"s": wall, "cpu_s": cpu, "peak_rss_mb": peak_kb / 1024, "tree_rss_mb": tree_kb / 1024,
            "exit": proc.returncode, "stderr_tail": err.strip().splitlines()[-3:]}


def _run_check(args: list[str]) -> dict:
    """A ``check`` run (exit 1: it found shader errors, still a run): figures plus the counts
    its own summary line gives (texts checked, errors, programs compiled, cached, workers)."""
    r = _run_measured(args, ok_codes=(0, 1))
    m = CHECK_SUMMARY.search("\n".join(r["stderr_tail"]))
    if m is None:
        raise RuntimeError(f"{' '.join(args)}: no summary line in {r['stderr_tail']}")
    texts, errors, warnings, compiled, workers, secs, cached = m.groups()
    r.update(checked=int(texts), errors=int(errors), warnings=int(warnings),
             compiled=int(compiled or 0), cached=int(cached or 0), workers=int(workers or 0),
             check_s=float(secs) if secs else None)
    programs = r["compiled"] or r["cached"]
    r["programs_per_s"] = programs / r["s"]
    r["programs_per_cpu_s"] = programs / r["cpu_s"] if r["cpu_s"] else None   # what load on a shared
    # machine leaves alone: the wall clock's rate there is the machine's, not check's
    if r["compiled"] and r["check_s"]:
        r["compiled_per_check_s"] = r["compiled"] / r["check_s"]   # check's own clock (no start-up)
    return r


def _check_sample(root: str, tmp: str, keys: int, seed: int = 0) -> tuple[str, dict]:
    """A ``--variants FILE`` of ``keys`` keys drawn (seeded) from the full matrix of every
    program, in proportion to the matrix (compose's keys dominate, as in the whole run)."""
    from shaderkit.programs import load_manifest
    from shaderkit.variants import VariantResolver

    manifest = load_manifest(os.path.join(root, "programs.toml"))
    resolver = VariantResolver(manifest)
    everything = [k for name in sorted(manifest.programs) for k in resolver.all_keys(manifest.programs[name])]
    chosen = sorted(random.Random(seed).sample(everything, min(keys, len(everything))),
                    key=lambda k: (k.program, k.values))
    path = os.path.join(tmp, "check-sample.json")
    with open(path, "w") as fh:
        json.dump([{"program": k.program, "defines": dict(k.values)} for k in chosen], fh)
    return path, {"keys": len(chosen), "of_keys": len(everything), "seed": seed}


def _tree_size(folder: str) -> dict:
    files = [os.path.join(d, f) for d, _, names in os.walk(folder) for f in names]
    return {"files": len(files), "bytes": sum(os.path.getsize(f) for f in files),
            "disk_bytes": sum(os.stat(f).st_blocks * 512 for f in files),
            "manifest_bytes": os.path.getsize(os.path.join(folder, "manifest.json"))}


RUNS = ("variants", "build_used", "build_used_texts", "build_all", "check_files", "check_used", "check_all")
THROUGHPUT = ("jobs_1", "jobs_2", "fresh_cache", "cached")


def project_steps() -> int:
    """The ticks of ``measure_project``: the matrix, the floor, the start-up, variants, the three
    builds, check of the stage files and of the used variants, the throughput runs (check_all
    is the fresh-cache one)."""
    return 2 + 5 + 2 + len(THROUGHPUT)


def measure_project(root: str, tmp: str, check_all: bool = False, check_keys: int = 400) -> dict:
    """The project's whole matrix: per program keys and programs; the commands as run."""
    from shaderkit import Preprocessor
    from shaderkit.matrix import Matrix, analyse_matrix
    from shaderkit.programs import load_manifest
    from shaderkit.variants import VariantResolver

    stage("project: matrix")
    manifest = load_manifest(os.path.join(root, "programs.toml"))
    matrix = Matrix(VariantResolver(manifest))
    programs = {name: analyse_matrix(matrix, manifest.programs[name]).as_json()
                for name in sorted(manifest.programs)}
    tick()
    # the floor: each distinct (stage file, target) preprocessed once, cold cache
    pp = Preprocessor([manifest.root])
    pairs = sorted({(manifest.stage_path(p, s), t) for p in manifest.programs.values() for s in p.stages
                    for t in manifest.targets})
    t0 = time.perf_counter()
    for path, target in pairs:
        pp.preprocess(path, target=target)
    floor = time.perf_counter() - t0
    tick()
    cli = [sys.executable, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "cli.py")]
    commands = {"startup": [sys.executable, "-c", "import shaderkit.cli, shaderkit.matrix, tqdm"],
                "variants": cli + ["variants", "--root", root],
                "build_used": cli + ["build", "--root", root, "--out", os.path.join(tmp, "dist-used")],
                "build_used_texts": cli + ["build", "--root", root, "--format", "texts",   # the baseline
                                           "--out", os.path.join(tmp, "dist-used-texts")],
                "build_all": cli + ["build", "--root", root, "--variants", "all",
                                    "--out", os.path.join(tmp, "dist-all")]}
    runs = {}
    for name, args in commands.items():
        stage(f"project: {name}")
        runs[name] = _run_measured(args)
        tick()
    # check: the stage files (its default), the reachable variants, the full matrix or a sample of
    # it; each first run with a fresh cache folder, as a first ``check`` on a machine
    if check_all:
        selection, sample = "all", None
    else:
        selection, sample = _check_sample(root, tmp, check_keys)
    check = cli + ["check", "--root", root]
    stage("project: check (stage files)")
    runs["check_files"] = _run_check(check)
    tick()
    stage("project: check --variants used")
    runs["check_used"] = _run_check(check + ["--variants", "used", "--cache-dir", os.path.join(tmp, "cache-used")])
    tick()
    every = check + ["--variants", selection]
    throughput = {}
    for name, extra in (("jobs_1", ["--no-cache", "--jobs", "1"]), ("jobs_2", ["--no-cache", "--jobs", "2"]),
                        ("fresh_cache", ["--cache-dir", os.path.join(tmp, "cache-all")]),
                        ("cached", ["--cache-dir", os.path.join(tmp, "cache-all")])):
        stage(f"project: check --variants all ({'sample' if sample else 'whole matrix'}), {name}")
        throughput[name] = _run_check(every + extra)
        tick()
    runs["check_all"] = throughput["fresh_cache"]
    return {"programs": programs, "stage_files_x_targets": len(pairs), "preprocess_each_once_s": floor,
            "runs": runs, "bundle_used": _tree_size(os.path.join(tmp, "dist-used")),
            "bundle_used_texts": _tree_size(os.path.join(tmp, "dist-used-texts")),
            "bundle_all": _tree_size(os.path.join(tmp, "dist-all")),
            "check_all": {"selection": "whole matrix" if sample is None else "sample", "sample": sample,
                          "cpus": os.cpu_count(), "load_average": list(os.getloadavg()),
                          "throughput": throughput}}


def _report_project(p: dict) -> None:
    print("[project] per program (full matrix = constraints applied; reachable = --variants used):")
    print(f"  {'program':<16}{'full keys':>10}{'programs':>10}{'texts':>7}{'reachable':>10}{'programs':>10}")
    for name, r in p["programs"].items():
        print(f"  {name:<16}{r['requested']:>10}{r['unique']:>10}{r['unique_texts']:>7}{r['reachable']:>10}"
              f"{r['reachable_unique']:>10}")
    print("  (keys and programs summed over targets)")
    print(f"  floor: {p['stage_files_x_targets']} stage file x target preprocessed once each: "
          f"{p['preprocess_each_once_s'] * 1000:.0f} ms; interpreter + imports: {p['runs']['startup']['s']:.2f} s")
    for name in RUNS:
        r = p["runs"][name]
        counts = ""
        if name.startswith("check"):
            counts = (f"  {r['checked']} text(s)" if name == "check_files" else
                      f"  {r['checked']} program(s), {r['compiled']} compiled on {r['workers']} worker(s), "
                      f"{r['cached']} from cache") + f", {r['errors']} error(s)"
        print(f"  {name:<16} {r['s']:6.2f} s ({r['cpu_s']:6.1f} CPU s)  peak RSS {r['peak_rss_mb']:6.0f} MB "
              f"(process tree {r['tree_rss_mb']:6.0f} MB){counts}")
    c = p["check_all"]
    what = ("the whole matrix" if c["sample"] is None else
            f"a seeded sample of {c['sample']['keys']} of its {c['sample']['of_keys']} keys (--check-all: all)")
    print(f"  check --variants all on {what}; {c['cpus']} CPU(s), load average {c['load_average'][0]:.1f}:")
    for name, label in (("jobs_1", "--jobs 1 --no-cache"), ("jobs_2", "--jobs 2 --no-cache"),
                        ("fresh_cache", "fresh cache (fills it)"), ("cached", "cached rerun")):
        r = c["throughput"][name]
        own = f", {r['compiled_per_check_s']:.1f}/s by check's clock" if "compiled_per_check_s" in r else ""
        print(f"    {label:<24} {r['compiled'] or r['cached']:6} program(s) {'from cache' if not r['compiled'] else 'compiled'}"
              f" in {r['s']:7.2f} s: {r['programs_per_s']:7.1f}/s{own}; {r['cpu_s']:.0f} CPU s: "
              f"{r['programs_per_cpu_s']:.1f}/CPU s; peak RSS {r['peak_rss_mb']:.0f} MB (tree {r['tree_rss_mb']:.0f} MB)")
    for name in ("bundle_used", "bundle_used_texts", "bundle_all"):
        b = p[name]
        print(f"  {name:<12} {b['files']} files, {b['bytes'] / 1e6:.2f} MB ({b['disk_bytes'] / 1e6:.2f} MB on disk), "
              f"manifest.json {b['manifest_bytes'] / 1e6:.2f} MB")


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench variants")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--root", default="shaders")
    parser.add_argument("--project", action="store_true",
                        help="also measure ROOT/programs.toml: per program keys and programs (full matrix "
                             "and reachable), time and peak RSS of variants, build (used, used as texts, all) and check "
                             "(stage files, used, all) as run, check's programs/s on 1 and 2 workers and cached")
    parser.add_argument("--check-all", action="store_true",
                        help="with --project: check the whole matrix (~16k programs, three compile passes and "
                             "a cached rerun: tens of minutes) instead of a sample of it")
    parser.add_argument("--check-keys", type=int, default=400, metavar="N",
                        help="with --project: keys of the full matrix in check's sample (default 400)")
    args = parser.parse_args(argv)
    if args.check_keys < 1:
        parser.error("--check-keys must be >= 1")
    os.environ["MESA_SHADER_CACHE_DISABLE"] = "true"  # measure compiles, not Mesa's disk cache
    try:
        from shaderkit.gl import create_context
        ctx = create_context()
    except Exception as err:
        print(f"no GL context, compile times skipped: {err}", file=sys.stderr)
        ctx = None
    out = {}
    project = args.project and os.path.exists(os.path.join(args.root, "programs.toml"))
    with steps("variants", (5 if ctx is not None else 4) + (project_steps() if project else 0)), \
            tempfile.TemporaryDirectory(prefix="shaderkit-variants-") as tmp:
        _measure_all(out, tmp, ctx, args, project)
    return _report(out, args)


def _measure_all(out: dict, tmp: str, ctx, args, project: bool) -> None:
    gen = _generated_project(tmp)
    folder = os.path.dirname(gen)
    out["generated_1000"] = measure_matrix(gen, ctx, [
        ("leaf_edit_shared", os.path.join(folder, "lib00.glsl")),   # in every fragment text
        ("leaf_edit_one_variant", os.path.join(folder, "extra.glsl"))])  # only under A == 3 && B == 7
    if project:
        out["project"] = measure_project(args.root, tmp, args.check_all, args.check_keys)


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
