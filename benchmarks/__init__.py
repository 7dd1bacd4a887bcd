"""Benchmarks behind ``cli.py bench NAME``: each prints a table (or JSON with --json).

Speed is reported as ratios against baselines measured in the same process, next to the
error or count that says the compared runs did the same work.

Progress (stderr only; stdout keeps the table or the JSON): a bench announces its steps once it
knows them and ticks per step, from wherever the step is done::

    with steps("sun", total, "step"):    # a bar with counts and an ETA on a terminal, else
        ...; tick()                       # one summary line when the block ends
    print(table)                          # after the block: the bar is gone by then

``stage(text)`` names what runs now (on the bar), ``note(text)`` prints a line above it.
Ctrl-C (SIGINT): KeyboardInterrupt in the main thread, the command exits 130 without a
traceback (cli's main); further SIGINTs are ignored, and if the clean-up has not finished
GRACE_S seconds after the first one the process ends anyway (exit 130).  Python children that
would print a KeyboardInterrupt traceback of their own: ``python_child(code)``; work that starts
a process pool: ``run_apart(code)``.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import statistics
import sys
import threading
from pathlib import Path

# SHADERKIT_BENCH_RESULTS: another folder for the NAME.json files (the tests use one)
RESULTS_DIR = Path(os.environ.get("SHADERKIT_BENCH_RESULTS") or Path(__file__).resolve().parent / "results")
GRACE_S = 1.0

BENCHMARKS = {
    "preprocess": "benchmarks.preprocess_bench",
    "variants": "benchmarks.variants_bench",
    "sun": "benchmarks.sun_bench",
    "renderer": "benchmarks.renderer_bench",
    "aoshadow": "benchmarks.aoshadow_bench",
    "hotreload": "benchmarks.hotreload_bench",
    "effects": "benchmarks.effects_bench",
    "scene": "benchmarks.scene_bench",
    "shadowtruth": "benchmarks.shadow_truth_bench",
    "tiles": "benchmarks.tiles_bench",
    "server": "benchmarks.server_bench",
    "viewer": "benchmarks.viewer_bench",
    "pipeline": "benchmarks.pipeline_bench",
    "lsp": "benchmarks.lsp_bench",
    "browser": "benchmarks.browser_bench",
}


_active: list = []   # the Progress of the running ``steps`` block(s), innermost last


@contextlib.contextmanager
def steps(name: str, total: int, unit: str = "step"):
    """The bench's progress on stderr (see the module doc); yields the ``Progress``."""
    from shaderkit.progress import Progress

    with Progress(total, f"bench {name}", unit, scale=total >= 10_000) as bar:
        _active.append(bar)
        try:
            yield bar
        finally:
            _active.remove(bar)
        bar.summary = (f"bench {name}: {bar.done}/{bar.total} {unit}(s) in {bar.seconds:.1f} s")


def tick(n: int = 1) -> None:
    """``n`` steps done (nothing outside a ``steps`` block)."""
    if _active:
        _active[-1].update(n)


def stage(text: str) -> None:
    """What runs now: shown after the counts on a terminal, nowhere else."""
    if _active:
        _active[-1].describe(text)


def note(text: str) -> None:
    """A line for stderr that is not progress (a fallback taken, a warning): above the bar."""
    if _active:
        _active[-1].write(text)
    else:
        print(text, file=sys.stderr)


# a child ``python -c`` that ends at once and silently on SIGINT (a terminal's Ctrl-C reaches
# the whole process group); its parent sees it gone and goes on with its own interrupt
QUIET_SIGINT = "import signal; signal.signal(signal.SIGINT, signal.SIG_DFL); "


def python_child(code: str) -> list[str]:
    """argv of ``python -c code`` that SIGINT ends without a traceback."""
    return [sys.executable, "-c", QUIET_SIGINT + code]


def run_apart(code: str, *args: str) -> str:
    """``python -c code ARGS`` in a session of its own, SIGINT ignored there (inherited by what
    it starts: a process pool's workers, which would each print a traceback of a Ctrl-C that
    reaches them while they start): the terminal's Ctrl-C reaches only this process, whose
    KeyboardInterrupt kills the child's whole group at once.  Returns the child's stdout."""
    import subprocess

    proc = subprocess.Popen([sys.executable, "-c", "import signal; signal.signal(signal.SIGINT, "
                             "signal.SIG_IGN); " + code, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate()
    except BaseException:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        raise
    if proc.returncode != 0:
        raise RuntimeError(f"python -c {code[:60]!r}... failed ({proc.returncode}): {err[-2000:]}")
    return out


@contextlib.contextmanager
def _interruptible():
    """The first SIGINT raises KeyboardInterrupt, ignores later ones and arms the deadline."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield      # ignored (a background job) or someone else's handler: left alone
        return

    def forced_exit():
        if sys.stderr is not None and sys.stderr.isatty():
            os.write(sys.stderr.fileno(), b"\r\x1b[K")   # the bar's line (no tqdm lock here)
        os._exit(130)

    def on_sigint(signum, frame):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        timer = threading.Timer(GRACE_S, forced_exit)
        timer.daemon = True
        timer.start()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    finally:
        if signal.getsignal(signal.SIGINT) is on_sigint:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def latency_summary(seconds: list[float]) -> dict:
    """n, p50, p95 and max in ms of a list of durations in seconds."""
    ms = sorted(v * 1000 for v in seconds)
    if not ms:
        return {"n": 0}
    p95 = ms[min(len(ms) - 1, max(0, round(0.95 * len(ms)) - 1))]
    return {"n": len(ms), "p50_ms": round(statistics.median(ms), 2), "p95_ms": round(p95, 2),
            "max_ms": round(ms[-1], 2)}


def interleaved_frames(pipeline, camera, runs: dict, reps: int) -> dict:
    """Frames of several configurations, round robin with a rotating start, so drift and
    background load favour none.  ``runs``: label -> (settings, program overrides); one warm-up
    frame each first (a tick per frame: ``len(runs) * (reps + 1)``).  Returns label -> the
    ``reps`` frames (``pipeline.overrides`` reset)."""
    labels = list(runs)
    frames = {label: [] for label in labels}
    for label in labels:  # warm-up: programs, tiles, textures, first draws
        pipeline.overrides = runs[label][1]
        pipeline.render(camera, runs[label][0])
        tick()
    for i in range(reps):
        for label in labels[i % len(labels):] + labels[:i % len(labels)]:
            settings, overrides = runs[label]
            pipeline.overrides = overrides
            frames[label].append(pipeline.render(camera, settings))
            tick()
    pipeline.overrides = {}
    return frames


def save_results(name: str, figures: dict) -> Path:
    """Write a run's figures to benchmarks/results/NAME.json (wherever the command ran from)."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    path.write_text(json.dumps(figures, indent=1) + "\n")
    return path


def run_benchmark(name: str, argv: list[str]) -> int:
    from shaderkit.errors import UsageError

    module = BENCHMARKS.get(name)
    if module is None:
        raise UsageError(f"unknown benchmark {name!r} (available: {', '.join(sorted(BENCHMARKS))})")
    main = importlib.import_module(module).main
    with _interruptible():
        return main(argv)
