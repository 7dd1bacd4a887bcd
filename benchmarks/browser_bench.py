"""``cli.py bench browser``: /view in headless Chromium (ANGLE on SwiftShader) against ``render``.

- save-to-pixel: ``--edits`` saves of compose.frag in a copy of the project's shaders served by
  ``cli.py serve --dem``; each edit makes the frame one solid colour that encodes its number (a
  new program text each time).  Per edit: the write (``os.replace``, wall clock) -> the page's
  ``data-revision`` raised (the revision's programs compiled and swapped in) -> the first canvas
  pixel of the edit's colour, read in a task after each animation frame; page times are
  ``performance.timeOrigin + now()``, put on this process's clock by a measured offset.
  p50 / p95 / max; an edit not seen within 30 s is lost.
- frame time: the same view (a preset's camera, ``--size``, the default variants, fixed light)
  drawn by the page (``shaderkitView.timeFrames``: draw + ``renderer.sync()`` per frame, on
  SwiftShader; ``sync`` reads one canvas pixel back, as Chromium's ``gl.finish()`` returns
  before the GPU process has drawn) and by ``Pipeline.render`` on Mesa llvmpipe in this process (profiled: its
  atmosphere + geometry + compose stages, each ``finish()``ed, the like of the page's draw; and
  the whole frame, selection and read-back included); interleaved rounds; medians and ratios.
- bytes: the Chrome DevTools protocol's ``Network.loadingFinished`` ``encodedDataLength``
  (headers + body as received) by kind, for the first view of a fresh profile (navigation to
  ``data-state`` ready and the reports after it) and per hot reload (from the write to the
  pixel, plus the frame report after it); the open ``/events`` stream by its
  ``Network.dataReceived`` chunks.  Uploads: the POST bodies' lengths.

Needs Debian's ``chromium``, the ``playwright`` package and the Austria DEM (``--dem``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import latency_summary, note, save_results, stage, steps, tick

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DEM = REPO.parent / "shared" / "data" / "austria_dem_wgs84.tif"
# tests/server/conftest.py CHROMIUM_FLAGS: SwiftShader through ANGLE, nothing from the network
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"]
EDIT_STAGES = ("save->revision", "revision->pixel", "save->pixel")


def colour(k: int) -> tuple[int, int, int]:
    return (k * 53 + 17) % 256, (k * 101 + 63) % 256, (k * 37 + 11) % 256


def edited_compose(original: str, k: int) -> str:
    """compose.frag with the frame set to edit k's colour before the end of main."""
    r, g, b = colour(k)
    lines = original.splitlines(keepends=True)
    end = max(i for i, text in enumerate(lines) if text.startswith("}"))
    lines.insert(end, f"    out_color = vec4({r}.0, {g}.0, {b}.0, 255.0) / 255.0;   // bench browser edit {k}\n")
    return "".join(lines)


def _save(path: Path, text: str) -> float:
    tmp = path.with_name(f".{path.name}.bench{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)
    return time.time()


class Server:
    """``cli.py serve --root ROOT --dem DEM`` on an ephemeral loopback port; its log in a file."""

    def __init__(self, root: Path, dem: Path, log: Path, variants: str = "defaults"):
        self.log = log
        with open(log, "w") as fh:
            self.proc = subprocess.Popen(
                [sys.executable, str(REPO / "cli.py"), "serve", "--root", str(root), "--port", "0",
                 "--variants", variants, "--dem", str(dem)],
                cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, text=True)
        deadline, self.url = time.monotonic() + 60, None
        while self.url is None and time.monotonic() < deadline and self.proc.poll() is None:
            found = re.search(r"(http://[^\s/]+)/", log.read_text())
            self.url = found and found.group(1)
            time.sleep(0.05)
        if self.url is None:
            self.stop()
            raise SystemExit(f"shaderkit bench browser: serve did not start:\n{log.read_text()}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Traffic:
    """Per request (CDP Network events): url, method, the phase it began in, bytes received."""

    def __init__(self):
        self.phase = "none"
        self.requests: dict[str, dict] = {}

    def attach(self, cdp) -> None:
        cdp.on("Network.requestWillBeSent", self._sent)
        cdp.on("Network.dataReceived", self._data)
        cdp.on("Network.loadingFinished", self._finished)

    def _sent(self, ev) -> None:
        req = ev["request"]
        body = req.get("postData") or ""
        self.requests[ev["requestId"]] = {"url": req["url"], "method": req["method"], "phase": self.phase,
                                          "sent": len(body.encode()), "chunks": 0, "received": None,
                                          "chunks_by_phase": {}}

    def _data(self, ev) -> None:
        r = self.requests.get(ev["requestId"])
        if r is not None:
            n = ev.get("encodedDataLength") or ev.get("dataLength") or 0
            r["chunks"] += n
            r["chunks_by_phase"][self.phase] = r["chunks_by_phase"].get(self.phase, 0) + n

    def _finished(self, ev) -> None:
        r = self.requests.get(ev["requestId"])
        if r is not None:
            r["received"] = int(ev["encodedDataLength"])

    @staticmethod
    def kind(url: str) -> str:
        path = url.split("?", 1)[0].split("#", 1)[0]
        for pattern, name in ((r"/view$", "page"), (r"/view/[\w.-]+\.js$", "modules"),
                              (r"/manifest\.json$", "manifest"), (r"/blob/", "blobs"),
                              (r"/tiles/metadata\.json$", "tile metadata"), (r"/tiles/", "tiles"),
                              (r"/diagnostics$", "reports"), (r"/events$", "events")):
            if re.search(pattern, path):
                return name
        return "other"

    def summary(self, phase: str) -> dict:
        by_kind: dict[str, dict] = {}
        for r in self.requests.values():
            kind = self.kind(r["url"])
            if kind == "events":          # the open stream: what arrived during the phase
                got = r["chunks_by_phase"].get(phase, 0)
                if not got and r["phase"] != phase:
                    continue
                entry = by_kind.setdefault(kind, {"requests": 0, "received": 0, "sent": 0})
                entry["requests"] += r["phase"] == phase
                entry["received"] += got
                continue
            if r["phase"] != phase:
                continue
            entry = by_kind.setdefault(kind, {"requests": 0, "received": 0, "sent": 0})
            entry["requests"] += 1
            entry["received"] += r["received"] if r["received"] is not None else r["chunks"]
            entry["sent"] += r["sent"]
        total = {k: sum(e[k] for e in by_kind.values()) for k in ("requests", "received", "sent")}
        return {"total": total, "by_kind": dict(sorted(by_kind.items()))}


# in the page: watch for edit k (the revision above `prev`, then the pixel of its colour)
WATCH_JS = """([r, g, b, prev]) => {
  const gl = document.getElementById("view").getContext("webgl2"), px = new Uint8Array(4);
  const w = window.__benchWatch = { revision: null, pixel: null };
  const now = () => performance.timeOrigin + performance.now();
  const obs = new MutationObserver(() => {
    if (w.revision === null && Number(document.body.dataset.revision) > prev) w.revision = now();
  });
  obs.observe(document.body, { attributes: true, attributeFilter: ["data-revision"] });
  const check = () => {
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.readPixels(gl.canvas.width >> 1, gl.canvas.height >> 1, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    if (px[0] === r && px[1] === g && px[2] === b) { w.pixel = now(); obs.disconnect(); return; }
    requestAnimationFrame(() => setTimeout(check, 0));   // after the frame's own callbacks
  };
  requestAnimationFrame(() => setTimeout(check, 0));
}"""


async def _clock_offset(page) -> tuple[float, float]:
    """(page wall clock - this process's time.time(), half the best round trip), seconds."""
    best = None
    for _ in range(9):
        t0 = time.time()
        t_page = await page.evaluate("() => performance.timeOrigin + performance.now()") / 1000.0
        t1 = time.time()
        if best is None or t1 - t0 < best[1] * 2:
            best = (t_page - (t0 + t1) / 2, (t1 - t0) / 2)
    return best


async def _ready(page, timeout_ms: float = 180_000) -> None:
    await page.wait_for_function("() => ['ready', 'error'].includes(document.body.dataset.state)",
                                 timeout=timeout_ms)
    state = await page.evaluate("() => [document.body.dataset.state, document.getElementById('message').textContent]")
    if state[0] != "ready":
        raise SystemExit(f"shaderkit bench browser: /view is in state {state[0]}: {state[1]}")


async def _settle(page, timings: int, timeout_ms: float = 30_000) -> None:
    """The page's frame report after a revision (its 5 timed frames, then the POST) is out."""
    await page.wait_for_function(f"() => window.shaderkitView.timings.length >= {timings}", timeout=timeout_ms)
    await page.wait_for_function("() => { const r = window.shaderkitView.reports;"
                                 " return r.length && r[r.length - 1].kind === 'frames'; }", timeout=timeout_ms)
    await asyncio.sleep(0.3)


def _render_setup(dem: Path, preset: str, size: tuple[int, int], query: str):
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    request = SceneRequest(dem=str(dem), preset=preset, size=size, fixed_light=True, url=query)
    source, _, camera, settings = build_scene(RenderSettings(), request, log=lambda message: None)
    ctx = create_context()
    pipeline = Pipeline(ctx, source, profile=True)
    return ctx, pipeline, camera, settings


def _preset_query(preset: str, size: tuple[int, int]) -> str:
    from shaderkit.renderer.scene.presets import preset_camera
    from shaderkit.renderer.scene.urlstate import GeoPoint, UrlState, encode_query
    from shaderkit.renderer.terrain.geo import world_to_lat_lon_alt

    camera = preset_camera(preset, size)
    eye, target = (GeoPoint(*(float(v) for v in world_to_lat_lon_alt(p))) for p in (camera.position, camera.target))
    return encode_query(UrlState(campos=eye, lookat=target, quality=0.5))


async def _run(args, root: Path, server: Server, out: dict) -> None:
    from playwright.async_api import async_playwright

    size = tuple(int(v) for v in args.size.lower().split("x"))
    query = _preset_query(args.preset, size)
    traffic = Traffic()
    compose = root / "compose.frag"
    original = compose.read_text()
    total = 1 + args.rounds + args.edits
    with steps("browser", total, "step"), tempfile.TemporaryDirectory(prefix="shaderkit-chromium-") as profile:
        async with async_playwright() as pw:
            context = await pw.chromium.launch_persistent_context(
                profile, executable_path=args.chromium, headless=True, args=CHROMIUM_FLAGS,
                viewport={"width": size[0], "height": size[1]}, device_scale_factor=1)
            try:
                page = context.pages[0] if context.pages else await context.new_page()
                cdp = await context.new_cdp_session(page)
                traffic.attach(cdp)
                await cdp.send("Network.enable")

                # -- first view of a fresh profile ------------------------------------------
                stage("first view")
                traffic.phase = "first view"
                started = time.perf_counter()
                await page.goto(server.url + "/view?" + query + "#client=bench-browser")
                await _ready(page)
                out["first_view"] = {"ready_s": round(time.perf_counter() - started, 2)}
                await _settle(page, 1)
                traffic.phase = "idle"
                out["first_view"]["bytes"] = traffic.summary("first view")
                info = await page.evaluate("() => ({driver: window.shaderkitView.driver, tiles: window.shaderkitView.tiles,"
                                           " revision: Number(document.body.dataset.revision)})")
                out["page"] = {"driver": info["driver"], "tiles": info["tiles"], "size": list(size),
                               "preset": args.preset}
                tick()

                # -- frame time: the page (SwiftShader) and render (llvmpipe), interleaved ----
                stage("frame time")
                ctx, pipeline, camera, settings = _render_setup(args.dem, args.preset, size, query)
                try:
                    out["render"] = {"driver": ctx.info["GL_RENDERER"], "version": ctx.info["GL_VERSION"]}
                    await page.evaluate("(n) => window.shaderkitView.timeFrames(n)", 3)     # warm-up
                    for _ in range(2):
                        frame = pipeline.render(camera, settings)
                    out["render"]["tiles"] = frame.stats.tiles
                    page_ms, draw_ms, whole_ms = [], [], []
                    for _ in range(args.rounds):
                        page_ms += await page.evaluate("(n) => window.shaderkitView.timeFrames(n)", args.frames)
                        for _ in range(args.frames):
                            s = pipeline.render(camera, settings).stats
                            draw_ms.append(sum(s.stages_ms.get(k, 0.0) for k in ("atmosphere", "geometry", "compose")))
                            whole_ms.append(s.total_ms)
                        tick()
                finally:
                    pipeline.release()
                    ctx.release()
                med = {k: statistics.median(v) for k, v in
                       (("page_draw_ms", page_ms), ("render_draw_ms", draw_ms), ("render_frame_ms", whole_ms))}
                out["frame_time"] = {
                    "frames": len(page_ms), **{k: round(v, 2) for k, v in med.items()},
                    "page_p95_ms": latency_summary([v / 1000 for v in page_ms])["p95_ms"],
                    "render_draw_p95_ms": latency_summary([v / 1000 for v in draw_ms])["p95_ms"],
                    "swiftshader_over_llvmpipe_draw": round(med["page_draw_ms"] / med["render_draw_ms"], 2),
                    "swiftshader_draw_over_render_frame": round(med["page_draw_ms"] / med["render_frame_ms"], 2)}

                # -- save-to-pixel over edits of compose.frag --------------------------------
                stage("edits")
                offset, uncertainty = await _clock_offset(page)
                out["clock"] = {"page_minus_here_ms": round(offset * 1000, 3),
                                "uncertainty_ms": round(uncertainty * 1000, 3)}
                rows, lost, reload_bytes = [], 0, []
                rng = random.Random(7)
                revision = info["revision"]
                timings = await page.evaluate("() => window.shaderkitView.timings.length")
                for k in range(1, args.edits + 1):
                    await asyncio.sleep(rng.uniform(0.2, 0.5))       # no phase lock with the watcher
                    await page.evaluate(WATCH_JS, [*colour(k), revision])
                    phase = traffic.phase = f"edit {k}"
                    t_write = _save(compose, edited_compose(original, k))
                    try:
                        await page.wait_for_function("() => window.__benchWatch.pixel !== null", timeout=30_000)
                    except Exception:                                # noqa: BLE001  (playwright's timeout)
                        lost += 1
                        note(f"bench browser: edit {k} not seen within 30 s")
                        traffic.phase = "idle"
                        revision = await page.evaluate("() => Number(document.body.dataset.revision)")
                        tick()
                        continue
                    watch = await page.evaluate("() => window.__benchWatch")
                    t_rev = None if watch["revision"] is None else watch["revision"] / 1000 - offset
                    t_pix = watch["pixel"] / 1000 - offset
                    rows.append({"save->revision": None if t_rev is None else t_rev - t_write,
                                 "revision->pixel": None if t_rev is None else t_pix - t_rev,
                                 "save->pixel": t_pix - t_write})
                    timings += 1
                    await _settle(page, timings)
                    traffic.phase = "idle"
                    reload_bytes.append(traffic.summary(phase))
                    revision = await page.evaluate("() => Number(document.body.dataset.revision)")
                    tick()
                _save(compose, original)
                stages_out = {s: latency_summary([r[s] for r in rows if r[s] is not None]) for s in EDIT_STAGES}
                out["save_to_pixel"] = {"edits": args.edits, "seen": len(rows), "lost": lost, "stages": stages_out}
                # the page's own timed frames after each edit's revision: the first one draws the
                # new program for the first time (ANGLE / SwiftShader build its pipeline then)
                timed = (await page.evaluate("() => window.shaderkitView.timings"))[-len(rows):] if rows else []
                if timed:
                    out["save_to_pixel"]["first_frame_after_revision_ms"] = round(
                        statistics.median(t["samples"][0] for t in timed), 1)
                    out["save_to_pixel"]["later_frames_ms"] = round(
                        statistics.median(v for t in timed for v in t["samples"][1:]), 1)
                if reload_bytes:
                    kinds = sorted({k for b in reload_bytes for k in b["by_kind"]})
                    out["hot_reload_bytes"] = {
                        "median_received": statistics.median(b["total"]["received"] for b in reload_bytes),
                        "median_sent": statistics.median(b["total"]["sent"] for b in reload_bytes),
                        "median_requests": statistics.median(b["total"]["requests"] for b in reload_bytes),
                        "by_kind_median_received": {k: statistics.median(b["by_kind"].get(k, {}).get("received", 0)
                                                                         for b in reload_bytes) for k in kinds},
                        "by_kind_median_requests": {k: statistics.median(b["by_kind"].get(k, {}).get("requests", 0)
                                                                         for b in reload_bytes) for k in kinds}}
            finally:
                await context.close()


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="cli.py bench browser", description=__doc__.split("\n")[0])
    parser.add_argument("--edits", type=int, default=20, help="saves of compose.frag timed (default 20)")
    parser.add_argument("--frames", type=int, default=20, help="frames per round and side (default 20)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved frame-time rounds (default 3)")
    parser.add_argument("--size", default="640x360", help="viewport and render size (default 640x360)")
    parser.add_argument("--preset", default="grossglockner", help="camera preset on the DEM")
    parser.add_argument("--dem", type=Path, default=DEFAULT_DEM, help=f"the DEM to serve (default {DEFAULT_DEM})")
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if not re.fullmatch(r"\d+x\d+", args.size.lower()):
        parser.error(f"--size {args.size!r}: want WxH")
    if args.edits < 1 or args.frames < 1 or args.rounds < 1:
        parser.error("--edits, --frames and --rounds must be at least 1")
    if not args.dem.exists():
        raise SystemExit(f"shaderkit bench browser: no DEM at {args.dem} (--dem FILE)")
    if not (args.chromium and os.access(args.chromium, os.X_OK)):
        raise SystemExit("shaderkit bench browser: chromium not found (apt-get install chromium; --chromium PATH)")
    out: dict = {"cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="shaderkit-browser-") as tmp:
        root = Path(tmp) / "shaders"
        shutil.copytree(REPO / "shaders", root, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
        server = Server(root, args.dem, Path(tmp) / "serve.log")
        try:
            asyncio.run(_run(args, root, server, out))
        finally:
            server.stop()
    save_results("browser", out)
    if args.json:
        print(json.dumps(out))
    else:
        _print(out)
    return 0


def _print(out: dict) -> None:
    p, r, f = out["page"], out["render"], out["frame_time"]
    print(f"view: {p['preset']} {p['size'][0]}x{p['size'][1]}, page {p['tiles']} tiles on {p['driver']['renderer']}; "
          f"render {r['tiles']} tiles on {r['driver']} ({r['version']})")
    print(f"frame time ({f['frames']} frames each, medians): page draw + sync {f['page_draw_ms']:.1f} ms "
          f"(p95 {f['page_p95_ms']:.1f}); render draw stages {f['render_draw_ms']:.1f} ms "
          f"(p95 {f['render_draw_p95_ms']:.1f}), whole render frame {f['render_frame_ms']:.1f} ms")
    print(f"  SwiftShader / llvmpipe (draw): {f['swiftshader_over_llvmpipe_draw']:.2f}x; "
          f"page draw / whole render frame: {f['swiftshader_draw_over_render_frame']:.2f}x")
    s = out["save_to_pixel"]
    print(f"save-to-pixel: {s['seen']} of {s['edits']} edits of compose.frag seen, lost {s['lost']} "
          f"(clock offset uncertainty {out['clock']['uncertainty_ms']:.2f} ms)")
    for name, v in s["stages"].items():
        if v.get("n"):
            print(f"  {name:16} p50 {v['p50_ms']:7.1f} ms  p95 {v['p95_ms']:7.1f} ms  max {v['max_ms']:7.1f} ms")
    if "first_frame_after_revision_ms" in s:
        print(f"  the page's timed frames after each edit (medians): the first {s['first_frame_after_revision_ms']:.1f} ms "
              f"(the new program's first draw), the next ones {s['later_frames_ms']:.1f} ms")
    fv = out["first_view"]
    print(f"first view (fresh profile): ready in {fv['ready_s']:.1f} s, {fv['bytes']['total']['requests']} requests, "
          f"{fv['bytes']['total']['received']:,} B received, {fv['bytes']['total']['sent']:,} B sent")
    for kind, e in fv["bytes"]["by_kind"].items():
        print(f"  {kind:14} {e['requests']:4d} requests  {e['received']:10,} B")
    h = out.get("hot_reload_bytes")
    if h:
        print(f"hot reload (median per edit): {h['median_requests']:g} requests, {h['median_received']:,.0f} B received, "
              f"{h['median_sent']:,.0f} B sent")
        for kind, v in h["by_kind_median_received"].items():
            print(f"  {kind:14} {h['by_kind_median_requests'][kind]:4g} requests  {v:10,.0f} B")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
