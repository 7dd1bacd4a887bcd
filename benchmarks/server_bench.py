"""``cli.py bench server``: the hot-reload server under abuse, and its throughput.

Each abuse case (issue 14) runs against a fresh ``cli.py serve``-like server process on
127.0.0.1, bounded in count and in time, while a separate probe process plays a well-behaved
client: it revalidates ``/manifest.json`` (``If-None-Match``, keep-alive) every 20 ms and
reports p50/p95/max latency and failures.  Cases::

    closed-waiters   connect-and-close long-polls and event streams, 4 x the slot limit
    deep-json        POST /diagnostics with JSON nested 200,000 deep
    big-reports      896 posts of ~245 KB logs from 128 client names, then every page of
                     GET /diagnostics and the status page (server RSS before and after)
    cross-site       POSTs with a foreign Origin and Content-Type text/plain
    conn-flood       3,000 connections held open sending a header byte now and then
    foreign-host     GETs with Host: evil.example (DNS rebinding)

Throughput: ``GET /manifest.json`` answered 304 and ``GET`` of one blob, against nginx and
``python -m http.server`` serving the same bundle, with one external load generator (wrk when
installed, else an aiohttp client) in the same run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

from benchmarks import latency_summary, python_child, save_results, stage, steps, tick

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROOT = os.path.join(REPO, "shaders")
GOALS = {"probe_p95_ms": 50, "over_nginx": 0.3, "over_http_server": 10}


# -- child processes -------------------------------------------------------------------------
def serve_main(argv) -> None:
    """Server process: ``ROOT [CONFIG_JSON]``; prints its port, serves until stdin closes."""
    import logging

    from shaderkit.server import ServerConfig, start_server

    logging.basicConfig(level=logging.INFO, format="shaderkit: %(message)s", stream=sys.stderr)
    overrides = json.loads(argv[1]) if len(argv) > 1 else {}

    async def run():
        srv = await start_server(ServerConfig(root=argv[0], host="127.0.0.1", port=0, **overrides))
        print(srv.port, flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
        await srv.close()

    asyncio.run(run())


def probe_main(argv) -> None:
    """Probe process: ``URL MAX_SECONDS``; a polite client until stdin closes; prints JSON."""
    import threading

    import aiohttp

    url, limit = argv[0], float(argv[1])
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()

    async def run():
        lat, failures, etag = [], {}, None
        deadline = time.monotonic() + limit
        timeout = aiohttp.ClientTimeout(total=5)
        async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=1), timeout=timeout) as s:
            print("ready", flush=True)
            while not stop.is_set() and time.monotonic() < deadline:
                start = time.perf_counter()
                try:
                    async with s.get(url + "/manifest.json",
                                     headers={"If-None-Match": etag} if etag else {}) as resp:
                        await resp.read()
                        if resp.status in (200, 304):
                            etag = resp.headers.get("ETag", etag)
                            lat.append(time.perf_counter() - start)
                        else:
                            failures[str(resp.status)] = failures.get(str(resp.status), 0) + 1
                except (aiohttp.ClientError, OSError, TimeoutError) as err:
                    failures[type(err).__name__] = failures.get(type(err).__name__, 0) + 1
                await asyncio.sleep(0.02)
        return lat, failures

    lat, failures = asyncio.run(run())
    print(json.dumps({**latency_summary(lat), "failures": failures}), flush=True)




def _child(fn: str, *args: str, stderr=None) -> subprocess.Popen:
    code = f"import sys; from benchmarks.server_bench import {fn}; {fn}(sys.argv[1:])"
    return subprocess.Popen([*python_child(code), *args], cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=stderr, text=True, bufsize=1)


def _end(proc: subprocess.Popen, timeout: float = 15) -> str:
    try:
        out, _ = proc.communicate("", timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return round(int(re.search(r"VmRSS:\s+(\d+)", fh.read())[1]) / 1024, 1)
    except (OSError, TypeError):
        return -1.0


class Server:
    """A server process for one case, with its log in a temp file."""

    def __init__(self, overrides: dict | None = None):
        self.log = tempfile.NamedTemporaryFile("w+", prefix="shaderkit-serve-", suffix=".log")
        self.proc = _child("serve_main", ROOT, json.dumps(overrides or {}), stderr=self.log)
        line = self.proc.stdout.readline()
        if not line.strip().isdigit():
            raise RuntimeError(f"the server did not start: {self.log_text()[-2000:]}")
        self.port = int(line)
        self.url = f"http://127.0.0.1:{self.port}"

    def log_text(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def close(self) -> dict:
        _end(self.proc)
        text = self.log_text()
        self.log.close()
        return {"log_bytes": len(text), "tracebacks": text.count("Traceback")}


# -- abuse cases (each bounded in count and time) ----------------------------------------------
async def _raw(port: int, data: bytes):
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(data)
    await writer.drain()
    return reader, writer


async def _close(conns) -> None:
    for _, w in conns:
        w.close()
    await asyncio.gather(*(w.wait_closed() for _, w in conns), return_exceptions=True)


async def _status(session, method, url, **kw) -> str:
    import aiohttp

    try:
        async with session.request(method, url, **kw) as resp:
            await resp.read()
            return str(resp.status)
    except (aiohttp.ClientError, OSError, TimeoutError) as err:
        return type(err).__name__


def _count(statuses) -> dict:
    out: dict = {}
    for s in statuses:
        out[s] = out.get(s, 0) + 1
    return out


async def case_closed_waiters(srv: Server, deadline: float) -> dict:
    import aiohttp

    rounds, opened = 4, 0
    for k in range(rounds):          # 4 x 256 long-polls + 4 x 256 streams, opened then closed
        path = "/changes?since=1&timeout=60" if k % 2 == 0 else "/events"
        conns = []
        for _ in range(256):
            if time.monotonic() > deadline:
                break
            conns.append(await _raw(srv.port, f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode()))
        opened += len(conns)
        await asyncio.sleep(0.2)
        await _close(conns)
    closed = time.monotonic()
    async with aiohttp.ClientSession() as s:
        while time.monotonic() < closed + 10:
            status = await _status(s, "GET", srv.url + "/changes?since=1&timeout=0.05")
            if status == "304":
                break
            await asyncio.sleep(0.02)
        freed = time.monotonic() - closed
        html = await (await s.get(srv.url + "/")).text()
    return {"opened_and_closed": opened, "slots_free_after_s": round(freed, 3),
            "first_answer_after": status, "status_page_lists_waiters": "None waiting." not in html}


async def case_deep_json(srv: Server, deadline: float) -> dict:
    import aiohttp

    body = b"[" * 200_000
    statuses = []
    async with aiohttp.ClientSession() as s:
        for _ in range(200):
            if time.monotonic() > deadline:
                break
            statuses.append(await _status(s, "POST", srv.url + "/diagnostics", data=body))
    return {"posts": len(statuses), "answers": _count(statuses)}


def _big_log(lines: int = 1100) -> str:
    return "".join(f"ERROR: 0:{1 + k % 40}: 'x{k}' : {'undeclared identifier ' * 9}\n" for k in range(lines))


async def case_big_reports(srv: Server, deadline: float) -> dict:
    import aiohttp

    async with aiohttp.ClientSession() as s:
        doc = await (await s.get(srv.url + "/manifest.json")).json()
        program = "tile" if "tile" in doc["programs"] else next(iter(doc["programs"]))
        variants = doc["programs"][program]["variants"]
        variant = next(iter(variants))
        target = next(iter(variants[variant]))
        stage = next(iter(variants[variant][target]["stages"]))
        log = _big_log()
        before = rss_mb(srv.proc.pid)
        statuses: list[str] = []
        sem = asyncio.Semaphore(8)

        async def post(k):
            body = json.dumps({"client": f"phone-{k % 128}", "revision": doc["revision"], "program": program,
                               "variant": variant, "target": target, "stage": stage, "log": log})
            async with sem:
                if time.monotonic() < deadline - 5:         # 5 s kept for the reading part
                    statuses.append(await _status(s, "POST", srv.url + "/diagnostics", data=body))

        start = time.monotonic()
        await asyncio.gather(*(post(k) for k in range(896)))
        post_s = time.monotonic() - start
        after = rss_mb(srv.proc.pid)
        pages, total, offset, start = 0, 0, 0, time.monotonic()
        slowest = 0.0
        while offset is not None and pages < 200 and time.monotonic() < deadline:
            t = time.monotonic()
            async with s.get(srv.url + "/diagnostics", params={"offset": offset}) as resp:
                raw = await resp.read()
            slowest = max(slowest, time.monotonic() - t)
            total += len(raw)
            offset = json.loads(raw)["next"]
            pages += 1
        t = time.monotonic()
        html = await (await s.get(srv.url + "/")).read()
        status_s = time.monotonic() - t
    return {"posts": len(statuses), "post_bytes": len(log) * len(statuses), "answers": _count(statuses),
            "posting_s": round(post_s, 2), "rss_mb_before": before, "rss_mb_after": after,
            "rss_mb_end": rss_mb(srv.proc.pid), "diagnostics_pages": pages, "diagnostics_bytes": total,
            "slowest_page_ms": round(slowest * 1000, 1), "status_page_bytes": len(html),
            "status_page_ms": round(status_s * 1000, 1)}


async def case_cross_site(srv: Server, deadline: float) -> dict:
    import aiohttp

    body = json.dumps({"client": "forged", "revision": 1, "program": "tile", "log": "ERROR: 0:1: 'x' : y\n"})
    statuses = []
    async with aiohttp.ClientSession() as s:
        for k in range(500):
            if time.monotonic() > deadline:
                break
            statuses.append(await _status(s, "POST", srv.url + "/diagnostics", data=body, headers={
                "Origin": f"https://evil-{k % 64}.example", "Content-Type": "text/plain"}))
        board = await (await s.get(srv.url + "/diagnostics")).json()
    return {"posts": len(statuses), "answers": _count(statuses), "clients_on_board": board["clients_total"]}


async def case_conn_flood(srv: Server, deadline: float, connections: int = 3000) -> dict:
    conns, errors = [], 0
    for _ in range(connections):
        if time.monotonic() > deadline - 6:
            break
        try:
            conns.append(await asyncio.wait_for(_raw(srv.port, b"GET / HTTP/1.1\r\n"), 2))
        except (OSError, TimeoutError):
            errors += 1
    refused = 0
    for _ in range(5):                     # hold 5 s, a header line now and then (slowloris)
        await asyncio.sleep(1)
        for r, w in conns:
            if not w.is_closing():
                try:
                    w.write(b"X: y\r\n")
                except (ConnectionError, OSError):
                    pass
    for r, _ in conns:
        try:
            data = r._buffer[:32] if hasattr(r, "_buffer") else b""
        except Exception:  # noqa: BLE001
            data = b""
        refused += bytes(data).startswith(b"HTTP/1.1 503")
    rss = rss_mb(srv.proc.pid)
    await _close(conns)
    return {"connections": len(conns), "connect_errors": errors, "refused_503": refused, "rss_mb": rss}


async def case_foreign_host(srv: Server, deadline: float) -> dict:
    import aiohttp

    statuses = []
    async with aiohttp.ClientSession() as s:
        for _ in range(2000):
            if time.monotonic() > deadline:
                break
            statuses.append(await _status(s, "GET", srv.url + "/main.frag", headers={"Host": "evil.example"}))
    return {"requests": len(statuses), "answers": _count(statuses)}


CASES = {"closed-waiters": case_closed_waiters, "deep-json": case_deep_json,
         "big-reports": case_big_reports, "cross-site": case_cross_site,
         "conn-flood": case_conn_flood, "foreign-host": case_foreign_host}


def abuse(names: list[str], seconds: float) -> dict:
    out = {}
    for name in names:
        stage(f"abuse: {name}")
        srv = Server({"watch": False, "variants": "defaults"})
        probe = _child("probe_main", srv.url, str(seconds + 30))
        try:
            probe.stdout.readline()                       # "ready"
            time.sleep(0.3)
            start = time.monotonic()
            res = asyncio.run(CASES[name](srv, time.monotonic() + seconds))
            res["seconds"] = round(time.monotonic() - start, 2)
        finally:
            lines = _end(probe).strip().splitlines()
            log = srv.close()
        res["probe"] = json.loads(lines[-1]) if lines else {"n": 0}
        res["server_log"] = log
        out[name] = res
        tick()
    return out


# -- throughput --------------------------------------------------------------------------------
def _wrk(url: str, headers: dict, seconds: float, connections: int) -> dict:
    argv = ["wrk", "-t1", f"-c{connections}", f"-d{seconds:g}s", "--timeout", "2s"]
    for k, v in headers.items():
        argv += ["-H", f"{k}: {v}"]
    out = subprocess.run(argv + [url], capture_output=True, text=True, timeout=seconds + 30).stdout
    rps = float(re.search(r"Requests/sec:\s*([\d.]+)", out)[1])
    bad = re.search(r"Non-2xx or 3xx responses:\s*(\d+)", out)
    sock = re.search(r"Socket errors:.*", out)
    return {"rps": round(rps), "non_2xx_3xx": int(bad[1]) if bad else 0,
            "socket_errors": sock[0] if sock else None}


async def _aiohttp_load(url: str, headers: dict, seconds: float, clients: int) -> dict:
    from benchmarks.hotreload_bench import _load

    return await _load(url, headers, seconds, clients)


def _measure(base: str, blob_path: str, seconds: float, connections: int, tool: str) -> dict:
    import urllib.request

    with urllib.request.urlopen(base + "/manifest.json", timeout=5) as resp:
        resp.read()
        etag, modified = resp.headers.get("ETag"), resp.headers.get("Last-Modified")
    validators = {"If-None-Match": etag} if etag else {"If-Modified-Since": modified}
    load = (lambda u, h: _wrk(u, h, seconds, connections)) if tool == "wrk" else \
        (lambda u, h: asyncio.run(_aiohttp_load(u, h, seconds, connections)))

    def run(url, headers):
        res = load(url, headers)
        tick()
        return res
    return {"manifest_304": run(base + "/manifest.json", validators), "blob": run(base + blob_path, {})}


def throughput(seconds: float, connections: int) -> dict:
    from shaderkit.build import IncrementalBuilder, write_bundle
    from shaderkit.server.static_servers import Nginx, PythonHttpServer, StaticServerUnavailable

    tool = "wrk" if shutil.which("wrk") else "aiohttp"
    out: dict = {"tool": tool, "connections": connections, "seconds_each": seconds}
    with tempfile.TemporaryDirectory(prefix="shaderkit-bundle-") as tmp:
        dist = os.path.join(tmp, "dist")
        builder = IncrementalBuilder(os.path.join(ROOT, "programs.toml"), variants="defaults")
        write_bundle(builder.build(), builder.manifest, dist)
        old = time.time() - 60
        for folder, _, names in os.walk(dist):
            for name in names:
                os.utime(os.path.join(folder, name), (old, old))
        with open(os.path.join(dist, "manifest.json")) as fh:
            doc = json.load(fh)
        variants = doc["programs"]["tile"]["variants"]
        digest = variants[next(iter(variants))]["gl330"]["stages"]["fragment"]
        out["blob_bytes"] = os.path.getsize(os.path.join(dist, "blobs", digest + ".glsl"))
        for name, cls in (("nginx", Nginx), ("http.server", PythonHttpServer)):
            stage(f"throughput: {name}")
            try:
                with cls(dist) as srv:
                    out[name] = _measure(srv.url, f"/blobs/{digest}.glsl", seconds, connections, tool)
            except StaticServerUnavailable as err:
                out[name] = {"unavailable": str(err)}
                tick(2)
        stage("throughput: shaderkit serve")
        srv = Server({"watch": False, "variants": "defaults"})
        try:
            out["shaderkit serve"] = _measure(srv.url, f"/blob/{digest}", seconds, connections, tool)
        finally:
            out["shaderkit serve"]["server_log"] = srv.close()
    ours = out["shaderkit serve"]
    for other, key in (("nginx", "over_nginx"), ("http.server", "over_http_server")):
        if "manifest_304" in out.get(other, {}):
            out[key] = {k: round(ours[k]["rps"] / max(1, out[other][k]["rps"]), 2) for k in ("manifest_304", "blob")}
    return out


# -- entry point -----------------------------------------------------------------------------
def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="cli.py bench server", description=__doc__.split("\n")[0])
    parser.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    parser.add_argument("--case-seconds", type=float, default=25.0, help="time bound of one case (default 25)")
    parser.add_argument("--seconds", type=float, default=3.0, help="load per throughput measure (default 3)")
    parser.add_argument("--connections", type=int, default=50, help="throughput connections (default 50)")
    parser.add_argument("--skip-abuse", action="store_true")
    parser.add_argument("--skip-throughput", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    names = [n for n in args.cases.split(",") if n]
    unknown = set(names) - set(CASES)
    if unknown:
        parser.error(f"unknown case(s) {sorted(unknown)}")
    out: dict = {"cpus": os.cpu_count(), "goals": GOALS}
    # steps: each abuse case, each throughput measure (2 per server: manifest 304, blob)
    with steps("server", (0 if args.skip_abuse else len(names)) + (0 if args.skip_throughput else 6)):
        if not args.skip_abuse:
            out["abuse"] = abuse(names, args.case_seconds)
        if not args.skip_throughput:
            out["throughput"] = throughput(args.seconds, args.connections)
    out["met"] = _met(out)
    save_results("server", out)
    print(json.dumps(out) if args.json else _table(out))
    return 0


def _met(out: dict) -> dict:
    met = {}
    for name, res in out.get("abuse", {}).items():
        p = res["probe"]
        met[name] = p.get("n", 0) > 0 and p.get("p95_ms", 1e9) < GOALS["probe_p95_ms"] and not p.get("failures")
    t = out.get("throughput", {})
    for key in ("over_nginx", "over_http_server"):
        if key in t:
            met[key] = all(v >= GOALS[key] for v in t[key].values())
    return met


def _table(out: dict) -> str:
    lines = []
    if "abuse" in out:
        lines.append(f"{'case':16} {'probe n':>7} {'p50 ms':>7} {'p95 ms':>7} {'max ms':>7}  failures  details")
        for name, res in out["abuse"].items():
            p = res["probe"]
            details = {k: v for k, v in res.items() if k not in ("probe",)}
            lines.append(f"{name:16} {p.get('n', 0):7d} {p.get('p50_ms', 0):7.1f} {p.get('p95_ms', 0):7.1f} "
                         f"{p.get('max_ms', 0):7.1f}  {json.dumps(p.get('failures', {}))}  {json.dumps(details)}")
    t = out.get("throughput")
    if t:
        lines.append(f"throughput ({t['tool']}, {t['connections']} connections, {t['seconds_each']:g} s each; "
                     f"blob {t['blob_bytes']} B)")
        for name in ("nginx", "http.server", "shaderkit serve"):
            r = t.get(name, {})
            if "manifest_304" in r:
                lines.append(f"  {name:16} manifest 304: {r['manifest_304']['rps']:7d} req/s   "
                             f"blob: {r['blob']['rps']:7d} req/s")
        for key in ("over_nginx", "over_http_server"):
            if key in t:
                lines.append(f"  shaderkit {key.replace('_', ' ')}: {t[key]}")
    lines.append(f"goals met: {out['met']}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
