"""``cli.py bench hotreload``: save-to-pixel latency of hot reload, and static-serving throughput.

Latency, per edit (``--edits N`` for each client mode, long-poll and 100 ms polling)::

    writer process saves probe.frag (atomic rename and plain write alternately)      t_write
    -> server process: watcher, debounce, snapshot, build, revision N published     t_publish
    -> client thread: manifest (/changes or a 304-revalidated poll)                 t_manifest
    -> only the new blobs fetched, checked against their hashes                     t_fetched
    -> frame loop: poll_ready, ProgramCache.reload + swap (moderngl link)           t_compiled
    -> first frame read back that shows the edit's colour                           t_pixel

Times are CLOCK_MONOTONIC (shared by the processes); the server's publish time comes from a
wrapper around ``RevisionStore.publish`` in the server process.  Each edit's colour encodes
its number (red, green at the top of the file, blue in a function at its end), so every frame
is checked: a pixel that is neither the previous edit's nor this edit's colour is a torn or
out-of-order update, an edit never seen within 5 s is lost.

Throughput: ``GET /manifest.json`` answered 304 and ``GET`` of one blob, 100 concurrent
keep-alive aiohttp clients for ``--seconds`` each, against nginx, ``python -m http.server``
(what the original suggested) and ``cli.py serve``, all serving the project's own shaders.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import subprocess
import sys
import tempfile
import time

from benchmarks import latency_summary, python_child, save_results, steps, tick

PROGRAMS = 'targets = ["gl330"]\n\n[programs.probe]\nvertex = "probe.vert"\nfragment = "probe.frag"\n'
VERT = ("void main() {\n    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));\n"
        "    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);\n}\n")
LIB = "#pragma once\nvec4 probe_colour(float r, float g, float b) { return vec4(r, g, b, 1.0); }\n"
STAGES = ("save->publish", "publish->manifest", "manifest->fetched", "fetched->compiled",
          "compiled->pixel", "save->pixel")
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def colour(k: int) -> tuple[int, int, int]:
    return k % 256, (k // 256) % 256, (k * 37 + 11) % 256


def probe_frag(k: int) -> str:
    r, g, b = colour(k)
    return (f'// edit {k}\n#include "lib/probe.glsl"\nconst float R = {r}.0 / 255.0;\n'
            f"const float G = {g}.0 / 255.0;\nfloat check_blue();\nout vec4 color;\n"
            "void main() { color = probe_colour(R, G, check_blue()); }\n"
            f"float check_blue() {{ return {b}.0 / 255.0; }}\n")


# -- child processes -------------------------------------------------------------------------
def serve_main(argv) -> None:
    """Server process: ``ROOT PUBLOG``; prints its port, serves until stdin closes."""
    from shaderkit.server import ServerConfig, start_server
    from shaderkit.server.revisions import RevisionStore

    root, publog = argv[0], argv[1]
    log = open(publog, "a", buffering=1)
    publish = RevisionStore.publish

    def timed(self, result):
        rev = publish(self, result)
        if rev is not None:
            log.write(f"{rev.number} {time.monotonic():.6f}\n")
        return rev

    RevisionStore.publish = timed

    async def run():
        srv = await start_server(ServerConfig(root=root, host="127.0.0.1", port=0))
        print(srv.port, flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
        await srv.close()

    try:
        asyncio.run(run())
    finally:
        log.close()


def writer_main(argv) -> None:
    """Writer process: for each ``k`` on stdin save edit k, then print ``k t_write``."""
    path = argv[0]
    for line in sys.stdin:
        k = int(line)
        text = probe_frag(k)
        if k % 2:                                  # atomic: temp file renamed over the target
            tmp = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.tmp{os.getpid()}")
            with open(tmp, "w") as fh:
                fh.write(text)
            os.replace(tmp, path)
        else:                                      # plain: truncate and write in place
            with open(path, "w") as fh:
                fh.write(text)
        print(k, f"{time.monotonic():.6f}", flush=True)


def _child(fn: str, *args: str) -> subprocess.Popen:
    code = f"import sys; from benchmarks.hotreload_bench import {fn}; {fn}(sys.argv[1:])"
    return subprocess.Popen([*python_child(code), *args], cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, bufsize=1)


def _end(proc: subprocess.Popen) -> None:
    proc.stdin.close()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
    proc.stdout.close()


# -- latency ---------------------------------------------------------------------------------


def _run_edits(url, mode, edits, first_k, writer, ctx, cache, frame_s) -> dict:
    import moderngl

    from shaderkit.renderer.reload.client import HotReload, ReloadClient

    client = ReloadClient(url, mode=mode, interval=0.1, targets=("gl330",), name=f"bench-{mode}").start()
    hot = HotReload(client, cache)
    handle = cache.get("probe")
    fbo = ctx.simple_framebuffer((4, 4))
    rows, lost, torn, worst_poll = [], 0, 0, 0.0
    rng = random.Random(first_k)
    try:
        deadline = time.monotonic() + 10
        while hot.revision is None and time.monotonic() < deadline:   # the revision already served
            hot.frame_boundary()
            time.sleep(0.005)
        for k in range(first_k, first_k + edits):
            idle_until = time.monotonic() + rng.uniform(0.02, 0.12)   # no phase lock with polls
            while time.monotonic() < idle_until:
                hot.frame_boundary()
                time.sleep(frame_s)
            writer.stdin.write(f"{k}\n")
            want, prev = colour(k), colour(k - 1)
            row, deadline = {"k": k}, time.monotonic() + 5
            while time.monotonic() < deadline:
                t0 = time.monotonic()
                report = hot.frame_boundary()
                worst_poll = max(worst_poll, time.monotonic() - t0) if report is None else worst_poll
                if report is not None:
                    row.update(revision=hot.revision.number, manifest=hot.revision.received,
                               fetched=hot.revision.fetched, compiled=time.monotonic(),
                               failed=len(report.failed))
                fbo.use()
                fbo.clear(0.0, 0.0, 0.0, 1.0)
                handle.vertex_array().render(moderngl.TRIANGLES, vertices=3)
                pixel = tuple(fbo.read(viewport=(0, 0, 1, 1), components=3))
                if pixel == want:
                    row["pixel"] = time.monotonic()
                    break
                if pixel != prev and pixel != (0, 0, 0):
                    torn += 1
                time.sleep(max(0.0, frame_s - (time.monotonic() - t0)))
            got_k, t_write = writer.stdout.readline().split()
            assert int(got_k) == k
            row["write"] = float(t_write)
            if "pixel" not in row:
                lost += 1
            rows.append(row)
            tick()
    finally:
        fbo.release()
        client.stop()
    return {"rows": rows, "lost": lost, "torn": torn, "client": client.stats.__dict__,
            "worst_idle_frame_boundary_ms": round(worst_poll * 1000, 3)}


def latency(edits: int, frame_ms: float, mesa_cache: bool = False) -> dict:
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.program_cache import ProgramCache

    # Mesa's on-disk shader cache would turn a rerun's JIT into a cache hit: measure it cold
    if not mesa_cache:
        os.environ["MESA_SHADER_CACHE_DISABLE"] = "true"
    out = {}
    with tempfile.TemporaryDirectory(prefix="shaderkit-hotreload-") as tmp:
        root = os.path.join(tmp, "shaders")
        os.makedirs(os.path.join(root, "lib"))
        for name, text in {"programs.toml": PROGRAMS, "probe.vert": VERT, "lib/probe.glsl": LIB,
                           "probe.frag": probe_frag(0)}.items():
            with open(os.path.join(root, name), "w") as fh:
                fh.write(text)
        publog = os.path.join(tmp, "published.txt")
        server = _child("serve_main", root, publog)
        writer = _child("writer_main", os.path.join(root, "probe.frag"))
        ctx = create_context()
        cache = ProgramCache(ctx, os.path.join(root, "programs.toml"), target="gl330", blocks=())
        try:
            url = f"http://127.0.0.1:{int(server.stdout.readline())}"
            k = 1
            for label, mode in (("longpoll", "longpoll"), ("poll_100ms", "poll")):
                out[label] = _run_edits(url, mode, edits, k, writer, ctx, cache, frame_ms / 1000)
                k += edits
        finally:
            cache.release()
            _end(writer)
            _end(server)
            ctx.release()
        published = {}
        with open(publog) as fh:
            for line in fh:
                n, t = line.split()
                published[int(n)] = float(t)
    for label, res in out.items():
        stages = {s: [] for s in STAGES}
        order_ok, last = True, 0
        for row in res.pop("rows"):
            if "pixel" not in row:
                continue
            if row.get("revision", 0) <= last:
                order_ok = False
            last = row.get("revision", last)
            pub = published.get(row.get("revision"))
            stamps = [row["write"], pub, row.get("manifest"), row.get("fetched"), row.get("compiled"),
                      row["pixel"]]
            for s, (a, b) in zip(STAGES, zip(stamps, stamps[1:])):
                if a is not None and b is not None:
                    stages[s].append(b - a)
            stages["save->pixel"].append(row["pixel"] - row["write"])
        res["stages"] = {s: latency_summary(v) for s, v in stages.items()}
        res["in_order"] = order_ok
        res["seen"] = len(stages["save->pixel"])
    return out


# -- throughput ------------------------------------------------------------------------------
async def _load(url: str, headers: dict, seconds: float, clients: int) -> dict:
    import aiohttp

    counts: dict = {}
    deadline = time.monotonic() + seconds
    connector = aiohttp.TCPConnector(limit=clients)
    async with aiohttp.ClientSession(connector=connector) as session:
        async def one():
            while time.monotonic() < deadline:
                # bounded: a request still open a second after the deadline counts as timed out
                timeout = aiohttp.ClientTimeout(total=deadline - time.monotonic() + 1.0)
                try:
                    async with session.get(url, headers=headers, timeout=timeout) as resp:
                        await resp.read()
                        status = resp.status if time.monotonic() <= deadline else "late"
                        counts[status] = counts.get(status, 0) + 1
                except (aiohttp.ClientError, OSError, TimeoutError) as err:
                    counts[type(err).__name__] = counts.get(type(err).__name__, 0) + 1
        start, cpu = time.monotonic(), time.process_time()
        await asyncio.gather(*(one() for _ in range(clients)))
        cpu = (time.process_time() - cpu) / (time.monotonic() - start)
    ok = sum(v for k, v in counts.items() if k in (200, 304))
    # generator_cpu near 1.0: the one-process load generator, not the server, was the limit
    return {"rps": round(ok / seconds), "requests": ok, "seconds": seconds,
            "answers": {str(k): v for k, v in counts.items()}, "generator_cpu": round(cpu, 2)}


async def _measure(base: str, blob_path: str, seconds: float, clients: int) -> dict:
    import aiohttp

    async with aiohttp.ClientSession() as session:
        async with session.get(base + "/manifest.json") as resp:
            await resp.read()
            etag, modified = resp.headers.get("ETag"), resp.headers.get("Last-Modified")
    validators = {"If-None-Match": etag} if etag else {"If-Modified-Since": modified}
    manifest = await _load(base + "/manifest.json", validators, seconds, clients)
    blob = await _load(base + blob_path, {}, seconds, clients)
    return {"manifest_304": manifest, "blob": blob, "validator": next(iter(validators))}


def throughput(seconds: float, clients: int) -> dict:
    from shaderkit.build import IncrementalBuilder, write_bundle
    from shaderkit.server.static_servers import Nginx, PythonHttpServer, StaticServerUnavailable

    out: dict = {"clients": clients, "seconds_each": seconds}
    with tempfile.TemporaryDirectory(prefix="shaderkit-bundle-") as tmp:
        dist = os.path.join(tmp, "dist")
        root = os.path.join(REPO, "shaders")
        builder = IncrementalBuilder(os.path.join(root, "programs.toml"), variants="defaults")
        write_bundle(builder.build(), builder.manifest, dist)  # as ``cli.py build`` writes it
        old = time.time() - 60                    # a settled bundle: its ETags are trusted
        for folder, _, names in os.walk(dist):
            for name in names:
                os.utime(os.path.join(folder, name), (old, old))
        with open(os.path.join(dist, "manifest.json")) as fh:
            doc = json.load(fh)
        digest = doc["programs"]["tile"]["variants"][next(iter(doc["programs"]["tile"]["variants"]))]
        digest = digest["gl330"]["stages"]["fragment"]
        out["blob_bytes"] = os.path.getsize(os.path.join(dist, "blobs", digest + ".glsl"))
        out["manifest_bytes"] = os.path.getsize(os.path.join(dist, "manifest.json"))
        for name, cls in (("nginx", Nginx), ("http.server", PythonHttpServer)):
            try:
                with cls(dist) as srv:
                    out[name] = asyncio.run(_measure(srv.url, f"/blobs/{digest}.glsl", seconds, clients))
            except StaticServerUnavailable as err:
                out[name] = {"unavailable": str(err)}
            tick()
        publog = os.path.join(tmp, "published.txt")
        server = _child("serve_main", root, publog)
        try:
            url = f"http://127.0.0.1:{int(server.stdout.readline())}"
            out["shaderkit serve"] = asyncio.run(_measure(url, f"/blob/{digest}", seconds, clients))
        finally:
            _end(server)
        tick()
    if "rps" in str(out.get("nginx")) and "rps" in str(out.get("http.server")):
        out["nginx_over_http_server"] = {
            k: round(out["nginx"][k]["rps"] / max(1, out["http.server"][k]["rps"]), 1)
            for k in ("manifest_304", "blob")}
    return out


# -- entry point -----------------------------------------------------------------------------
def republish(edits: int, variants: str = "used", format: str = "matrix") -> dict:
    """The project's own shaders under the server's build, ``variants`` "used" (the default
    sets) or "all" (the full matrix), ``format`` "matrix" (the default: residuals and a variant
    table) or "texts" (every variant's texts: the baseline): a code-only edit and a
    directive edit of ``encoder.glsl``, which every stage that decodes normals includes.  Each
    edit is a new snapshot, as the watcher hands over; timed: snapshot read + build (what
    stands between the debounce and the publish) and the manifest's encoding (the first
    request after the publish pays it)."""
    from shaderkit.bundle import manifest_bytes
    from shaderkit.resources import bundled_shader_root
    from shaderkit.server.build import SnapshotBuilder
    from shaderkit.server.config import ServerConfig
    from shaderkit.server.revisions import RevisionStore
    from shaderkit.server.snapshot import read_snapshot

    config = ServerConfig()
    with tempfile.TemporaryDirectory() as tmp:
        root = os.path.join(tmp, "shaders")
        import shutil
        shutil.copytree(bundled_shader_root(), root, ignore=shutil.ignore_patterns("__pycache__", "*.py"))

        def snap():
            return read_snapshot(root, extensions=config.extensions, max_file_bytes=config.max_file_bytes,
                                 max_tree_bytes=config.max_tree_bytes, max_files=config.max_files)

        builder = SnapshotBuilder(variants=variants, format=format)
        store = RevisionStore(root)

        def publish() -> tuple[float, float, object]:
            start = time.perf_counter()
            result = builder.build(snap())
            if not result.ok:
                raise RuntimeError(f"the edited project does not build: {result.errors[:1]}")
            built = time.perf_counter()
            rev = store.publish(result)
            size = len(manifest_bytes(rev.document(store.epoch, [])))
            return built - start, time.perf_counter() - built, (result, size)

        build_s, _, (first, size) = publish()
        out = {"variants_mode": variants, "format": format, "cold_build_s": round(build_s, 3), "manifest_bytes": size,
               "variants": sum(sum(bundle_counts(p).values()) for p in first.programs.values()),
               "texts": len(first.blobs)}
        path = os.path.join(root, "encoder.glsl")
        for kind in ("code-only", "directive"):
            builds, encodes = [], []
            for k in range(edits):
                with open(path, "a", encoding="utf-8") as fh:
                    fh.write(f"\nfloat shaderkit_bench_{kind[0]}{k}() {{ return {k}.0; }}\n" if kind == "code-only"
                             else f"\n#define SHADERKIT_BENCH_{k} {k}\n")
                build_s, encode_s, _ = publish()
                tick()
                builds.append(build_s)
                encodes.append(encode_s)
            out[kind] = latency_summary(builds)
            out[kind + " manifest"] = latency_summary(encodes)
    return out


def bundle_counts(entry) -> dict:
    from shaderkit.bundle import program_targets

    return program_targets(entry)


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="cli.py bench hotreload", description=__doc__.split("\n")[0])
    parser.add_argument("--edits", type=int, default=100, help="edits per client mode (default 100)")
    parser.add_argument("--frame-ms", type=float, default=4.0, help="frame loop period (default 4)")
    parser.add_argument("--seconds", type=float, default=3.0, help="load per throughput measure")
    parser.add_argument("--clients", type=int, default=100, help="concurrent keep-alive clients")
    parser.add_argument("--mesa-cache", action="store_true",
                        help="keep Mesa's disk shader cache on (a rerun then skips llvmpipe's JIT)")
    parser.add_argument("--skip-throughput", action="store_true")
    parser.add_argument("--project-edits", type=int, default=10,
                        help="edits of the project's encoder.glsl per kind, timed through the server's build")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    # steps: each edit of both client modes, each project edit of three republish runs, three servers
    total = 2 * args.edits + 3 * 2 * args.project_edits + (0 if args.skip_throughput else 3)
    with steps("hotreload", total, "step"):
        out = {"edits_per_mode": args.edits, "frame_ms": args.frame_ms, "cpus": os.cpu_count(),
               "mesa_shader_cache": "on" if args.mesa_cache else "disabled",
               "latency": latency(args.edits, args.frame_ms, args.mesa_cache)}
        lp = out["latency"]["longpoll"]
        out["target"] = {"longpoll_p95_ms": 100, "measured_p95_ms": lp["stages"]["save->pixel"].get("p95_ms"),
                         "met": (lp["stages"]["save->pixel"].get("p95_ms", 1e9) <= 100 and lp["lost"] == 0
                                 and lp["torn"] == 0 and lp["in_order"])}
        if args.project_edits:
            out["project_republish"] = republish(args.project_edits)
            out["project_republish_texts"] = republish(args.project_edits, "used", "texts")   # the baseline
            out["project_republish_all"] = republish(args.project_edits, "all")
        if not args.skip_throughput:
            out["throughput"] = throughput(args.seconds, args.clients)
    save_results("hotreload", out)
    if args.json:
        print(json.dumps(out))
    else:
        _print(out)
    return 0


def _print(out: dict) -> None:
    for label, res in out["latency"].items():
        print(f"{label}: {res['seen']} of {out['edits_per_mode']} edits seen, lost {res['lost']}, "
              f"torn {res['torn']}, in order {res['in_order']}")
        for name, s in res["stages"].items():
            if s.get("n"):
                print(f"  {name:20} p50 {s['p50_ms']:7.1f} ms  p95 {s['p95_ms']:7.1f} ms  max {s['max_ms']:7.1f} ms")
    for key, label, goal in (("project_republish", "default sets", 200),
                             ("project_republish_texts", "default sets, --format texts (baseline)", 200),
                             ("project_republish_all", "--variants all", 1000)):
        r = out.get(key)
        if not r:
            continue
        print(f"project shaders, {label} ({r['variants']} variants x target, {r['texts']} texts, manifest "
              f"{r['manifest_bytes']:,} B): cold build {r['cold_build_s']} s")
        for kind in ("code-only", "directive"):
            s, m = r[kind], r[kind + " manifest"]
            print(f"  {kind:10} edit of encoder.glsl -> built: p50 {s['p50_ms']:7.1f} ms  p95 {s['p95_ms']:7.1f} ms"
                  f"  (target <= {goal} ms); + manifest encoded p50 {m['p50_ms']:.1f} ms")
    t = out.get("throughput")
    if t:
        for name in ("nginx", "http.server", "shaderkit serve"):
            r = t.get(name, {})
            if "manifest_304" in r:
                print(f"{name:16} manifest 304: {r['manifest_304']['rps']:7d} req/s   "
                      f"blob ({t['blob_bytes']} B): {r['blob']['rps']:7d} req/s")
        if "nginx_over_http_server" in t:
            print(f"nginx / http.server: {t['nginx_over_http_server']}")
    print(f"target p95 <= 100 ms (long-poll): {'met' if out['target']['met'] else 'NOT met'} "
          f"({out['target']['measured_p95_ms']} ms)")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
