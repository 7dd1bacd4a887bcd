"""Frame profiler: the original's timers (TimerManager) over our pipeline (``cli.py profile``).

::

    FrameProfiler(ctx) -- GPU timer queries? (not on llvmpipe) --+
      ProfiledPipeline._stage(name): timestamps around each stage |-> Timer(name, group):
      pipeline FrameStats.stages_ms (CPU, finish()ed on fallback) |   240-frame history,
      frame wall time -> cpu_total                                 +   exponential average 1/60

Timers as the original names them: ssao, atmosphere, tiles, shadowmap, compose (group GPU),
gpu_total, cpu_total (group TOTAL); plus our CPU-only stages (group CPU).  GPU queries are
GL_TIMESTAMP pairs in two banks: a frame writes one bank and reads the other (the previous
frame), so reading never waits; a result not ready yet is dropped and counted, never waited
for.  On llvmpipe the GPU clock is the CPU rasterising in threads, and a query says nothing
the CPU does not, so there the GPU group is CPU time around ``ctx.finish()`` per stage.
"""

from __future__ import annotations

import time
from collections import deque
from contextlib import contextmanager

from .rawgl import TimerQueries

HISTORY_FRAMES = 240
AVERAGE_WEIGHT = 1.0 / 60.0
GPU_TIMERS = ("ssao", "atmosphere", "tiles", "shadowmap", "compose")
TOTAL_TIMERS = ("gpu_total", "cpu_total")
STAGE_TIMERS = {"atmosphere": "atmosphere", "shadows": "shadowmap", "geometry": "tiles",
                "ssao": "ssao", "compose": "compose"}  # pipeline stage -> original timer
GL_TIMESTAMP = 0x8E28


def is_software_renderer(ctx) -> bool:
    name = str(ctx.info.get("GL_RENDERER", "")).lower()
    return any(word in name for word in ("llvmpipe", "softpipe", "swrast", "software"))


class Timer:
    """One named measurement: the last 240 values and an exponential average."""

    def __init__(self, name: str, group: str, history: int = HISTORY_FRAMES,
                 weight: float = AVERAGE_WEIGHT):
        self.name, self.group, self.weight = name, group, weight
        self.history: deque = deque(maxlen=history)
        self.average: float | None = None

    def add(self, ms: float) -> None:
        self.history.append(float(ms))
        self.average = ms if self.average is None else self.average + self.weight * (ms - self.average)

    @property
    def last(self) -> float | None:
        return self.history[-1] if self.history else None

    def summary(self) -> dict:
        values = list(self.history)
        if not values:
            return {"group": self.group, "frames": 0}
        return {"group": self.group, "frames": len(values), "last": values[-1], "average": self.average,
                "mean": sum(values) / len(values), "min": min(values), "max": max(values),
                "history": values}


class _QueryBank:
    """GL_TIMESTAMP query pairs for one frame, through eglGetProcAddress (moderngl's Query
    can only block on its result)."""

    def __init__(self, gl):
        self.gl = gl
        self.free: list[int] = []
        self.pending: dict[str, list[tuple[int, int]]] = {}

    def stamp(self) -> int:
        q = self.free.pop() if self.free else self.gl.new_query()
        self.gl.query_counter(q, GL_TIMESTAMP)
        return q

    def collect(self, wait: bool) -> tuple[dict[str, float], bool]:
        """(stage -> ms, complete); incomplete banks are dropped (their queries reused)."""
        pairs = [p for spans in self.pending.values() for p in spans]
        ready = wait or all(self.gl.available(end) for _, end in pairs)
        out = {}
        if ready:
            for name, spans in self.pending.items():
                out[name] = sum(self.gl.result(b) - self.gl.result(a) for a, b in spans) / 1e6
            if pairs:
                out["__total__"] = (max(self.gl.result(b) for _, b in pairs)
                                    - min(self.gl.result(a) for a, _ in pairs)) / 1e6
        self.free.extend(q for pair in pairs for q in pair)
        self.pending = {}
        return out, ready


class FrameProfiler:
    """Timers for a run of frames; ``gpu=None`` picks GPU queries unless on a software renderer
    (``gpu=True`` forces them there: the mechanics can be tested, the numbers mean nothing)."""

    def __init__(self, ctx, gpu: bool | None = None, history: int = HISTORY_FRAMES):
        self.ctx = ctx
        self.renderer = str(ctx.info.get("GL_RENDERER", "unknown"))
        software = is_software_renderer(ctx)
        self.gpu = (not software) if gpu is None else bool(gpu)
        self.note = (f"GPU timer queries on {self.renderer}" + (" (forced: meaningless here)" if software else "")
                     if self.gpu else
                     f"{self.renderer}: GPU timers are meaningless here; the GPU group is CPU time "
                     "around ctx.finish() per stage")
        self.timers: dict[str, Timer] = {n: Timer(n, "GPU", history) for n in GPU_TIMERS}
        self.timers.update({n: Timer(n, "TOTAL", history) for n in TOTAL_TIMERS})
        self._history = history
        self.dropped = 0       # GPU banks not ready when read (never waited for)
        self.frames = 0
        self._in_frame = False
        self._gl = TimerQueries() if self.gpu else None
        self._banks = [_QueryBank(self._gl), _QueryBank(self._gl)] if self.gpu else []

    def _timer(self, name: str, group: str) -> Timer:
        if name not in self.timers:
            self.timers[name] = Timer(name, group, self._history)
        return self.timers[name]

    @contextmanager
    def gpu_span(self, stage: str):
        """Timestamps around a pipeline stage, into this frame's bank (GPU mode only)."""
        if not (self.gpu and self._in_frame):  # warm-up frames are not timed
            yield
            return
        bank = self._banks[self.frames % 2]
        start = bank.stamp()
        try:
            yield
        finally:
            bank.pending.setdefault(stage, []).append((start, bank.stamp()))

    def begin_frame(self) -> None:
        self._in_frame = True
        if self.gpu:  # the other bank holds the previous frame: read it if done, else drop it
            self._take(self._banks[(self.frames + 1) % 2], wait=False)

    def _take(self, bank: _QueryBank, wait: bool) -> None:
        if not bank.pending:
            return
        results, ready = bank.collect(wait)
        if not ready:
            self.dropped += 1
            return
        for stage, ms in results.items():
            if stage == "__total__":
                self.timers["gpu_total"].add(ms)
            elif stage in STAGE_TIMERS:
                self.timers[STAGE_TIMERS[stage]].add(ms)

    def end_frame(self, stats, cpu_total_ms: float) -> None:
        """Record a frame from the pipeline's FrameStats (CPU per stage) and its wall time."""
        gpu_sum = 0.0
        for stage, ms in stats.stages_ms.items():
            if stage in STAGE_TIMERS:
                if self.gpu:  # CPU submission cost, apart from the GPU's time
                    self._timer(f"cpu_{stage}", "CPU").add(ms)
                else:
                    self.timers[STAGE_TIMERS[stage]].add(ms)
                    gpu_sum += ms
            else:
                self._timer(stage, "CPU").add(ms)
        if not self.gpu:
            self.timers["gpu_total"].add(gpu_sum)
        self.timers["cpu_total"].add(cpu_total_ms)
        self.frames += 1
        self._in_frame = False

    def finish(self) -> None:
        """After the last frame: wait for the outstanding bank (profiling is over)."""
        if self.gpu:
            self.ctx.finish()
            self._take(self._banks[(self.frames + 1) % 2], wait=True)

    def release(self) -> None:
        if self._gl is not None:
            self._gl.release()

    def summary(self) -> dict:
        return {"renderer": self.renderer, "gpu_timers": self.gpu, "note": self.note,
                "frames": self.frames, "dropped_gpu_frames": self.dropped,
                "history_frames": self._history, "average_weight": AVERAGE_WEIGHT,
                "timers": {n: t.summary() for n, t in self.timers.items()}}


def profiled_pipeline(ctx, source, profiler: FrameProfiler, **kwargs):
    """A Pipeline whose stages are also GPU-timed; on fallback each stage ends in finish()."""
    from .pipeline import Pipeline

    class ProfiledPipeline(Pipeline):
        @contextmanager
        def _stage(self, name):
            with profiler.gpu_span(name), Pipeline._stage(self, name):
                yield

    return ProfiledPipeline(ctx, source, profile=not profiler.gpu, **kwargs)


def profile_frames(pipeline, profiler: FrameProfiler, camera, settings, frames: int, warmup: int = 2,
                   tick=None):
    """Render ``warmup`` untimed frames (compiles, uploads), then ``frames`` timed ones;
    ``tick(1)`` after each (a progress bar)."""
    for _ in range(warmup):
        pipeline.render(camera, settings)
        if tick:
            tick(1)
    for _ in range(frames):
        profiler.begin_frame()
        start = time.perf_counter()
        frame = pipeline.render(camera, settings)
        profiler.end_frame(frame.stats, (time.perf_counter() - start) * 1e3)
        if tick:
            tick(1)
    profiler.finish()
    return frame


def format_table(summary: dict) -> str:
    lines = [summary["note"], f"{summary['frames']} frames, exponential average weight 1/60",
             f"{'timer':<16}{'group':<7}{'last':>9}{'avg':>9}{'mean':>9}{'min':>9}{'max':>9}  ms"]
    for name, t in summary["timers"].items():
        if t["frames"]:
            lines.append(f"{name:<16}{t['group']:<7}" + "".join(
                f"{t[k]:>9.2f}" for k in ("last", "average", "mean", "min", "max")))
        else:
            lines.append(f"{name:<16}{t['group']:<7}{'-':>9}  (stage not run)")
    if summary["gpu_timers"] and summary["dropped_gpu_frames"]:
        lines.append(f"{summary['dropped_gpu_frames']} GPU frame(s) not ready when read: dropped")
    return "\n".join(lines)


def write_chart(summary: dict, path: str) -> None:
    """Stacked per-stage bars per frame (GPU group) with cpu_total and gpu_total as lines."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    timers = summary["timers"]
    n = max((t["frames"] for t in timers.values()), default=0)
    bottom = [0.0] * n
    for name in GPU_TIMERS:
        values = timers[name].get("history", [])
        if not values or not any(values):
            continue
        values = [0.0] * (n - len(values)) + values
        ax.bar(range(n), values, bottom=bottom, width=1.0, label=name)
        bottom = [b + v for b, v in zip(bottom, values)]
    for name, style in (("gpu_total", "k-"), ("cpu_total", "r--")):
        values = timers[name].get("history", [])
        if values:
            ax.plot(range(n - len(values), n), values, style, linewidth=1, label=name)
    ax.set_xlabel("frame")
    ax.set_ylabel("ms")
    ax.set_title(summary["note"], fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
