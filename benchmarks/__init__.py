"""Benchmarks behind ``cli.py bench NAME``: each prints a table (or JSON with --json).

Speed is reported as ratios against baselines measured in the same process, next to the
error or count that says the compared runs did the same work.
"""

from __future__ import annotations

import importlib
import json
import statistics
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"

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
}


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
    frame each first.  Returns label -> the ``reps`` frames (``pipeline.overrides`` reset)."""
    labels = list(runs)
    frames = {label: [] for label in labels}
    for label in labels:  # warm-up: programs, tiles, textures, first draws
        pipeline.overrides = runs[label][1]
        pipeline.render(camera, runs[label][0])
    for i in range(reps):
        for label in labels[i % len(labels):] + labels[:i % len(labels)]:
            settings, overrides = runs[label]
            pipeline.overrides = overrides
            frames[label].append(pipeline.render(camera, settings))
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
    return importlib.import_module(module).main(argv)
