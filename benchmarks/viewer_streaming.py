"""``cli.py bench viewer --streaming``: streamed tiles against one blocking fetch (issue 16 item 5).

The embedded DEM's tile source slowed to ``--delay`` s per fetch (``SlowSource``: a real wait,
as a slow disk or server gives), the headless streaming ``Pipeline`` (the viewer's, no window)
against the default one, which fetches every tile before it draws.  In one process, the runs
interleaved round robin with a rotating start:

- cold start (a fresh pipeline, nothing loaded): the first frame, the view >= 99 % covered
  (at most 1 % of the blocking frame's terrain pixels show no terrain: G-buffer position w,
  -1 where no tile was drawn, so sky or the ground plane shows there) and complete
  (``stats.pending`` 0), and the fetches it took;
- camera jump, preset ``--from`` -> ``--to`` (everything of the first view loaded): the terrain
  pixels showing none (holes) in each frame while the details stream (max / mean), the time to complete.

A streamed run draws as the viewer's on-demand loop does: a frame, then the next one on a tile's
arrival (``on_arrival``) or after FRAME_WAIT_S.  Every final streamed picture is compared with
the blocking one (share of pixels beyond the golden tolerance).
"""

from __future__ import annotations

import statistics
import threading
import time

import numpy as np

from benchmarks import stage, tick

COVERED = 0.01       # "covered": at most this share of the terrain shows none (holes)
FRAME_WAIT_S = 0.25  # a streamed frame's longest wait for an arrival
TOLERANCE = 6        # per channel, 1/255 steps (the goldens' default)
KINDS = ("cold_blocking", "cold_streamed", "jump_blocking", "jump_streamed")


class SlowSource:
    """A real tile source whose every fetch takes ``delay`` seconds longer; counts fetches."""

    def __init__(self, source, delay: float):
        self.source, self.delay = source, delay
        self._lock = threading.Lock()
        self.fetches = 0

    def __getattr__(self, name):
        return getattr(self.source, name)

    def fetch(self, tile):
        with self._lock:
            self.fetches += 1
        time.sleep(self.delay)
        return self.source.fetch(tile)


class _Scene:
    """One GL context, one program cache, the source, and per camera its blocking picture and
    terrain mask (``_terrain``)."""

    def __init__(self, size, delay: float):
        from shaderkit.renderer.gpu.gl_context import create_context
        from shaderkit.renderer.gpu.pipeline import DEFAULT_MANIFEST
        from shaderkit.renderer.gpu.program_cache import ProgramCache
        from shaderkit.renderer.terrain.dem import load_jacksboro
        from shaderkit.renderer.terrain.demtiles import DemTileSource

        self.size, self.delay = size, delay
        self.ctx = create_context()
        self.cache = ProgramCache(self.ctx, DEFAULT_MANIFEST)
        self.source = DemTileSource(load_jacksboro())
        self.views: dict = {}

    def view(self, preset: str):
        """(camera, expected picture, terrain mask)."""
        if preset not in self.views:
            from shaderkit.renderer.scene.presets import preset_camera

            camera = preset_camera(preset, self.size)
            pipeline = self.pipeline(self.source)
            try:
                self.views[preset] = (camera, pipeline.render(camera).image, _terrain(pipeline))
            finally:
                pipeline.release()
        return self.views[preset]

    def pipeline(self, source, streaming: bool = False):
        from shaderkit.renderer.gpu.pipeline import Pipeline

        return Pipeline(self.ctx, source, cache=self.cache, streaming=streaming)

    def release(self) -> None:
        self.cache.release()
        self.ctx.release()


def _terrain(pipeline) -> np.ndarray:
    """The last frame's pixels that show terrain (G-buffer position w >= 0; the clear value -1
    where no tile was drawn: sky or the ground plane there)."""
    return pipeline.targets.gbuffer.read_all("position")[..., 3] >= 0


def _holes(pipeline, terrain) -> float:
    """The share of the blocking frame's terrain pixels that show no terrain in the last frame."""
    return float((terrain & ~_terrain(pipeline)).sum() / max(terrain.sum(), 1))


def _off(image, expected) -> float:
    diff = np.abs(image.astype(np.int16) - expected.astype(np.int16))
    return float((diff > TOLERANCE).any(axis=-1).mean())


def _stream(pipeline, camera, terrain, timeout: float = 120.0) -> dict:
    """Frames until one is complete, each after an arrival (or FRAME_WAIT_S), from now."""
    arrived = threading.Event()
    pipeline.loader.on_arrival = arrived.set
    start = time.perf_counter()
    first = covered = None
    holes, frame_ms, stages = [], [], []
    while True:
        arrived.clear()
        t0 = time.perf_counter()
        frame = pipeline.render(camera)
        now = time.perf_counter()
        frame_ms.append((now - t0) * 1e3)
        stages.append({k: round(v, 1) for k, v in frame.stats.stages_ms.items()})
        holes.append(_holes(pipeline, terrain))
        first = now - start if first is None else first
        if covered is None and holes[-1] <= COVERED:
            covered = now - start
        if frame.stats.pending == 0:
            break
        if now - start > timeout:
            raise RuntimeError(f"bench viewer --streaming: the view did not complete in {timeout:.0f} s")
        arrived.wait(FRAME_WAIT_S)
    pipeline.loader.on_arrival = None
    slowest = max(range(len(frame_ms) - 1), key=frame_ms.__getitem__, default=len(frame_ms) - 1)
    return {"first_s": first, "covered_s": covered, "complete_s": now - start, "frames": len(frame_ms),
            "holes_max": max(holes), "holes_mean": statistics.fmean(holes),
            "slowest_streamed_frame_ms": frame_ms[slowest], "slowest_frame_stages_ms": stages[slowest],
            "image": frame.image}


def cold_blocking(scene, preset: str) -> dict:
    camera, expected, _ = scene.view(preset)
    source = SlowSource(scene.source, scene.delay)
    pipeline = scene.pipeline(source)
    try:
        start = time.perf_counter()
        image = pipeline.render(camera).image
        seconds = time.perf_counter() - start
    finally:
        pipeline.release()
    return {"first_s": seconds, "covered_s": seconds, "complete_s": seconds, "fetches": source.fetches,
            "off_fraction": _off(image, expected)}


def cold_streamed(scene, preset: str) -> dict:
    camera, expected, terrain = scene.view(preset)
    source = SlowSource(scene.source, scene.delay)
    pipeline = scene.pipeline(source, streaming=True)
    try:
        out = _stream(pipeline, camera, terrain)
    finally:
        pipeline.release()
    image = out.pop("image")
    return {**out, "fetches": source.fetches, "off_fraction": _off(image, expected)}


def _warm(scene, source, here, streaming: bool):
    """A pipeline with every tile of ``here`` loaded and drawn (streamed: as the viewer got there,
    its coarse stand-ins loaded too)."""
    pipeline = scene.pipeline(source, streaming)
    camera, _, terrain = scene.view(here)
    try:
        if streaming:
            _stream(pipeline, camera, terrain)
            pipeline.loader.wait_idle(120)
        pipeline.render(camera)
    except BaseException:
        pipeline.release()
        raise
    return pipeline


def jump_blocking(scene, here: str, there: str) -> dict:
    camera, expected, _ = scene.view(there)
    source = SlowSource(scene.source, scene.delay)
    pipeline = _warm(scene, source, here, False)
    try:
        fetches = source.fetches
        start = time.perf_counter()
        image = pipeline.render(camera).image
        seconds = time.perf_counter() - start
    finally:
        pipeline.release()
    return {"complete_s": seconds, "fetches": source.fetches - fetches, "off_fraction": _off(image, expected)}


def jump_streamed(scene, here: str, there: str) -> dict:
    camera, expected, terrain = scene.view(there)
    source = SlowSource(scene.source, scene.delay)
    pipeline = _warm(scene, source, here, True)
    try:
        fetches = source.fetches
        out = _stream(pipeline, camera, terrain)
    finally:
        pipeline.release()
    image = out.pop("image")
    return {**out, "fetches": source.fetches - fetches, "off_fraction": _off(image, expected)}


def _summary(runs: list[dict]) -> dict:
    """Per figure: the median and [min, max] over the runs."""
    out = {}
    for key in runs[0]:
        values = [r[key] for r in runs if isinstance(r[key], (int, float))]
        if values:
            out[key] = {"median": statistics.median(values), "min": min(values), "max": max(values)}
    return out


def measure(size: tuple[int, int], delay: float, reps: int, here: str, there: str) -> dict:
    """``reps`` rounds of the four runs (KINDS), interleaved; a tick per run (4 * reps + 1)."""
    stage("streaming: the reference pictures")
    scene = _Scene(size, delay)
    try:
        scene.view(here), scene.view(there)
        tick()
        calls = {"cold_blocking": lambda: cold_blocking(scene, here),
                 "cold_streamed": lambda: cold_streamed(scene, here),
                 "jump_blocking": lambda: jump_blocking(scene, here, there),
                 "jump_streamed": lambda: jump_streamed(scene, here, there)}
        runs = {kind: [] for kind in KINDS}
        for i in range(reps):
            for kind in KINDS[i % len(KINDS):] + KINDS[:i % len(KINDS)]:
                stage(f"streaming: {kind.replace('_', ', ')} ({i + 1}/{reps})")
                runs[kind].append(calls[kind]())
                tick()
        renderer = scene.ctx.info["GL_RENDERER"]
    finally:
        scene.release()
    return {"size": f"{size[0]}x{size[1]}", "delay_s": delay, "reps": reps, "from": here, "to": there,
            "covered_at_most_holes": COVERED, "renderer": renderer,
            "summary": {kind: _summary(r) for kind, r in runs.items()}, "runs": runs}


def render_table(res: dict) -> str:
    s = res["summary"]

    def fig(kind, key, scale=1.0, fmt="{:.2f}"):
        v = s[kind].get(key)
        if v is None:
            return "-"
        return (fmt.format(v["median"] * scale) + " [" + fmt.format(v["min"] * scale) + "-"
                + fmt.format(v["max"] * scale) + "]")

    lines = [(f"streamed tiles, source {res['delay_s']} s per fetch, {res['size']}, {res['reps']} interleaved "
              f"rounds, median [min-max] ({res['renderer']}); jump: {res['from']} -> {res['to']}"),
             f"{'':34} {'blocking':>22} {'streamed':>22}"]
    rows = [("cold start: first frame (s)", "cold", "first_s", 1.0, "{:.2f}"),
            ("cold start: >= 99 % covered (s)", "cold", "covered_s", 1.0, "{:.2f}"),
            ("cold start: complete (s)", "cold", "complete_s", 1.0, "{:.2f}"),
            ("cold start: fetches", "cold", "fetches", 1.0, "{:.0f}"),
            ("jump: complete (s)", "jump", "complete_s", 1.0, "{:.2f}"),
            ("jump: fetches", "jump", "fetches", 1.0, "{:.0f}"),
            ("jump: holes (terrain px as sky), max %", "jump", "holes_max", 100.0, "{:.2f}"),
            ("jump: holes, mean %", "jump", "holes_mean", 100.0, "{:.2f}"),
            ("streamed: slowest frame (ms)", "cold", "slowest_streamed_frame_ms", 1.0, "{:.0f}"),
            ("final picture vs blocking: off (%)", "cold", "off_fraction", 100.0, "{:.2f}")]
    for label, part, key, scale, fmt in rows:
        blocking = fig(f"{part}_blocking", key, scale, fmt)
        streamed = fig(f"{part}_streamed", key, scale, fmt)
        lines.append(f"{label:34} {blocking:>22} {streamed:>22}")
    cold, jump = s["cold_streamed"]["complete_s"]["median"], s["jump_streamed"]["complete_s"]["median"]
    lines.append(f"streamed / blocking, complete: cold {cold / s['cold_blocking']['complete_s']['median']:.2f}, "
                 f"jump {jump / s['jump_blocking']['complete_s']['median']:.2f}")
    return "\n".join(lines)
