"""``cli.py bench viewer``: the desktop viewer against ``render``, its hot-reload latency, idle CPU.

- frame time: ``view --frames N --report`` (continuous loop: the pipeline, the upload of the
  frame, the text overlay, the swap) against the pipeline ``render`` runs, in this process on
  the headless EGL context, for the same view (the embedded DEM's preset), settings and size;
  medians after the warm-up frames, and their ratio;
- save-to-visible-pixel latency: a viewer on a copy of the shaders; ``--edits`` saves of
  compose.frag, each a new text (a new program to link), spaced out; per edit, from the write
  (this process's perf_counter, CLOCK_MONOTONIC like the viewer's) to the end of the swap of the
  first frame drawn after the program was swapped in (the viewer's report); continuous and
  on-demand loops; p50 / p95 / max;
- idle CPU: the viewer's user + system CPU seconds per wall second over ``--idle-s`` with the
  loop on demand and nothing changing, against the continuous loop;
- streamed tiles (benchmarks/viewer_streaming.py; ``--streaming``: this part alone, headless):
  a source slowed to ``--delay`` s per fetch, blocking against streamed, cold start and a camera
  jump; written to results/viewer_streaming.json.

Needs a display (not ``--streaming``): ``$DISPLAY``, else an Xvfb it starts (``apt-get install xvfb``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time

from benchmarks import save_results, stage, steps, tick

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINE = "out_color = vec4(colour, 1.0);"


def _xvfb():
    """(DISPLAY, process or None)."""
    if os.environ.get("DISPLAY"):
        return os.environ["DISPLAY"], None
    if shutil.which("Xvfb") is None:
        raise SystemExit("shaderkit bench viewer: no DISPLAY and no Xvfb (apt-get install xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1920x1200x24", "-nolisten", "tcp"],
                            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    number = b""
    while not number.endswith(b"\n"):
        chunk = os.read(read, 16)
        if not chunk:
            break
        number += chunk
    os.close(read)
    return f":{number.decode().strip()}", proc


def _view_cmd(size, *args):
    return [sys.executable, os.path.join(REPO, "cli.py"), "view", "--size", size, "--no-hud", *args]


def _env(display):
    return dict(os.environ, DISPLAY=display, PYTHONPATH=REPO)


@contextlib.contextmanager
def _running_viewer(display, size: str, *args):
    """A ``view`` subprocess, yielded once it logged "view: ready"; SIGTERM and its exit awaited
    when the block ends, killed where that did not happen (an error, a timeout)."""
    proc = subprocess.Popen(_view_cmd(size, *args), env=_env(display), stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if "view: ready" in line:
                break
        yield proc
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _median_interval(times, skip):
    gaps = [b - a for a, b in zip(times[skip:], times[skip + 1:])]
    return statistics.median(gaps) * 1e3


def _render_frames(size: str, frames: int, warmup: int) -> float:
    """Median ms per frame of the pipeline as ``render`` runs it (headless EGL, this process)."""
    from shaderkit.cli.render import parse_size
    from shaderkit.renderer.gpu.gl_context import create_context
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    source, _, camera, settings = build_scene(RenderSettings(), SceneRequest(size=parse_size(size)),
                                              log=lambda m: None)
    ctx = create_context()
    pipeline = Pipeline(ctx, source)
    try:
        times = []
        for i in range(frames + warmup):
            start = time.perf_counter()
            pipeline.render(camera, settings)
            if i >= warmup:
                times.append((time.perf_counter() - start) * 1e3)
    finally:
        pipeline.release()
        ctx.release()
    return statistics.median(times)


def measure_frames(display, size: str, frames: int, warmup: int, tmp: str) -> dict:
    """render, the viewer, render again (the machine is shared: the two brackets show the drift)."""
    stage(f"frames {size}")
    before = _render_frames(size, frames, warmup)
    tick()
    report = os.path.join(tmp, f"frames-{size}.json")
    subprocess.run(_view_cmd(size, "--frames", str(frames + warmup), "--report", report, "--no-watch"),
                   env=_env(display), check=True, capture_output=True, timeout=600)
    tick()
    with open(report) as fh:
        doc = json.load(fh)
    viewer_ms = _median_interval(doc["frame_times"], warmup)
    pipeline_ms = statistics.median(doc["frame_ms"][warmup:])
    after = _render_frames(size, frames, warmup)
    tick()
    render_ms = (before + after) / 2
    return {"size": size, "frames": frames, "viewer_frame_ms": viewer_ms, "viewer_pipeline_ms": pipeline_ms,
            "render_frame_ms": render_ms, "render_before_after_ms": [before, after],
            "ratio": viewer_ms / render_ms}


def _edit_text(text: str, k: int) -> str:
    return text.replace(LINE, f"out_color = vec4(colour * {1.0 - (k % 50) / 100.0:.2f} + {k} * 1e-9, 1.0);")


def measure_latency(display, size: str, edits: int, on_demand: bool, tmp: str) -> dict:
    from shaderkit.resources import bundled_shader_root

    root = os.path.join(tmp, f"shaders-{'demand' if on_demand else 'loop'}")
    shutil.copytree(bundled_shader_root(), root, ignore=shutil.ignore_patterns("__pycache__", "__init__.py"))
    compose = os.path.join(root, "compose.frag")
    with open(compose) as fh:
        original = fh.read()
    report = os.path.join(tmp, f"latency-{on_demand}.json")
    args = ["--shaders", root, "--report", report] + (["--on-demand"] if on_demand else [])
    stage(f"latency, {'on demand' if on_demand else 'continuous'}")
    with _running_viewer(display, size, *args):
        time.sleep(1.5)   # the first frames (compiles, uploads) are done
        writes = []
        for k in range(1, edits + 1):
            text = _edit_text(original, k)
            writes.append(time.perf_counter())
            with open(compose, "w") as fh:
                fh.write(text)
            time.sleep(0.6)
            tick()
    with open(report) as fh:
        doc = json.load(fh)
    start = doc["clock_start"]
    frames = [start + t for t in doc["frame_times"]]
    reloads = [e for e in doc["events"] if e["kind"] == "reload" and e["swapped"]]
    noticed = [start + e["first_event"] for e in doc["events"] if e["kind"] == "files"]
    latencies, lost, to_event = [], 0, []
    for k, written in enumerate(writes):
        nxt = writes[k + 1] if k + 1 < len(writes) else float("inf")
        seen = next((t for t in noticed if written <= t < nxt), None)
        if seen is not None:
            to_event.append((seen - written) * 1e3)
        swap = next((start + e["t"] for e in reloads if written <= start + e["t"] < nxt), None)
        if swap is None:
            lost += 1
            continue
        shown = next((f for f in frames if f >= swap), None)
        if shown is None:
            lost += 1
            continue
        latencies.append((shown - written) * 1e3)
    latencies.sort()

    def pct(p):
        return latencies[min(len(latencies) - 1, round(p / 100 * (len(latencies) - 1)))] if latencies else None
    return {"loop": "on demand" if on_demand else "continuous", "edits": edits, "seen": len(latencies),
            "lost": lost, "p50_ms": pct(50), "p95_ms": pct(95), "max_ms": max(latencies, default=None),
            "save_to_file_event_p50_ms": statistics.median(to_event) if to_event else None,
            "frame_ms_median": _median_interval(doc["frame_times"], 3) if len(doc["frame_times"]) > 4 else None}


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_idle(display, size: str, seconds: float) -> dict:
    out = {}
    for mode, extra in (("on demand", ["--on-demand"]), ("continuous", [])):
        stage(f"idle CPU, {mode}")
        with _running_viewer(display, size, "--no-watch", *extra) as proc:
            time.sleep(2.0)
            c0, t0 = _cpu_seconds(proc.pid), time.perf_counter()
            time.sleep(seconds)
            c1, t1 = _cpu_seconds(proc.pid), time.perf_counter()
        out[mode] = (c1 - c0) / (t1 - t0)
        tick()
    return {"size": size, "seconds": seconds, "cpu_per_s_on_demand": out["on demand"],
            "cpu_per_s_continuous": out["continuous"]}


def render_table(res: dict) -> str:
    lines = ["frame time (median ms): viewer loop vs render's pipeline, same view and size"]
    for f in res["frames"]:
        lines.append(f"  {f['size']:>9}  viewer {f['viewer_frame_ms']:7.1f}  (its pipeline "
                     f"{f['viewer_pipeline_ms']:6.1f})  render {f['render_frame_ms']:7.1f} (before/after "
                     f"{f['render_before_after_ms'][0]:.1f}/{f['render_before_after_ms'][1]:.1f})  "
                     f"ratio {f['ratio']:.2f}")
    lines.append("save -> visible pixel (ms)")
    for lat in res["latency"]:
        lines.append(f"  {lat['loop']:>11}: p50 {lat['p50_ms']:.0f}  p95 {lat['p95_ms']:.0f}  max "
                     f"{lat['max_ms']:.0f}  ({lat['seen']}/{lat['edits']} edits seen, {lat['lost']} lost; "
                     f"save -> file event p50 {lat['save_to_file_event_p50_ms']:.0f})")
    idle = res["idle"]
    lines.append(f"CPU seconds per second, {idle['size']}, nothing changing: on demand "
                 f"{idle['cpu_per_s_on_demand']:.3f}, continuous {idle['cpu_per_s_continuous']:.2f}")
    lines.append(res["renderer"])
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench viewer")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--sizes", default="320x180,1280x720", help="frame-time sizes, comma separated")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--edits", type=int, default=20, help="saves per loop mode")
    parser.add_argument("--latency-size", default="640x360")
    parser.add_argument("--idle-s", type=float, default=5.0)
    parser.add_argument("--streaming", action="store_true",
                        help="only the streamed-tiles figures (headless, no display needed)")
    parser.add_argument("--streaming-size", default="320x180")
    parser.add_argument("--delay", type=float, default=0.3, help="streaming: seconds added to each fetch")
    parser.add_argument("--reps", type=int, default=3, help="streaming: interleaved rounds")
    args = parser.parse_args(argv)
    if args.frames < 2 or args.edits < 1 or args.idle_s <= 0 or args.reps < 1 or args.delay < 0:
        print("shaderkit bench viewer: --frames >= 2, --edits >= 1, --idle-s > 0, --reps >= 1, --delay >= 0",
              file=sys.stderr)
        return 2
    from benchmarks import viewer_streaming

    if args.streaming:
        streamed = _streaming(args)
        print(json.dumps(streamed) if args.json else viewer_streaming.render_table(streamed))
        return 0
    display, xvfb = _xvfb()
    sizes = args.sizes.split(",")
    try:
        # steps: per size render, view, render; each edit of both loop modes; each idle mode
        with steps("viewer", 3 * len(sizes) + 2 * args.edits + 2), \
                tempfile.TemporaryDirectory(prefix="shaderkit-viewer-bench-") as tmp:
            res = {"frames": [measure_frames(display, s, args.frames, 3, tmp) for s in sizes],
                   "latency": [measure_latency(display, args.latency_size, args.edits, mode, tmp)
                               for mode in (False, True)],
                   "idle": measure_idle(display, args.latency_size, args.idle_s)}
        from shaderkit.gl import create_context
        ctx = create_context()
        res["renderer"] = f"{ctx.info['GL_RENDERER']}, {os.cpu_count()} CPU(s)"
        ctx.release()
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(10)
    save_results("viewer", res)
    streamed = _streaming(args)
    print(json.dumps({**res, "streaming": streamed}) if args.json else
          render_table(res) + "\n" + viewer_streaming.render_table(streamed))
    return 0


def _streaming(args) -> dict:
    """The streamed-tiles figures (benchmarks/viewer_streaming.py), written to viewer_streaming.json."""
    from benchmarks import viewer_streaming
    from shaderkit.cli.render import parse_size

    with steps("viewer --streaming", 4 * args.reps + 1, "run"):
        res = viewer_streaming.measure(parse_size(args.streaming_size), args.delay, args.reps,
                                       "jacksboro", "jacksboro_escarpment")
    save_results("viewer_streaming", res)
    return res


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
