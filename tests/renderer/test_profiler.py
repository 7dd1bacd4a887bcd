"""The frame profiler: timers, history and average, double-buffered GPU queries, the CLI."""

from __future__ import annotations

import json

import pytest

from .pipeline_support import default_camera, embedded_source, gl_ok, shared_cache  # noqa: F401


def test_timer_history_and_exponential_average():
    from shaderkit.renderer.gpu.profiler import Timer

    t = Timer("tiles", "GPU", history=240, weight=1 / 60)
    for i in range(300):
        t.add(float(i))
    assert len(t.history) == 240 and t.history[0] == 60.0 and t.last == 299.0
    expected = 0.0
    for i in range(1, 300):
        expected += (i - expected) / 60
    assert t.average == pytest.approx(expected)
    assert t.summary()["min"] == 60.0


def test_original_timer_names_and_groups(gl_context):
    from shaderkit.renderer.gpu.profiler import FrameProfiler

    profiler = FrameProfiler(gl_context)
    groups = {n: t.group for n, t in profiler.timers.items()}
    assert groups == {"ssao": "GPU", "atmosphere": "GPU", "tiles": "GPU", "shadowmap": "GPU",
                      "compose": "GPU", "gpu_total": "TOTAL", "cpu_total": "TOTAL"}
    profiler.release()


def test_profile_frames_on_this_renderer(gl_ok, shared_cache, embedded_source):  # noqa: F811
    from shaderkit.renderer.gpu.profiler import (
        FrameProfiler,
        is_software_renderer,
        profile_frames,
        profiled_pipeline,
    )
    from shaderkit.renderer.scene.settings import RenderSettings

    profiler = FrameProfiler(gl_ok)
    pipeline = profiled_pipeline(gl_ok, embedded_source, profiler, cache=shared_cache)
    try:
        profile_frames(pipeline, profiler, default_camera(), RenderSettings(ssao=True), frames=4)
    finally:
        pipeline.release()
        profiler.release()
    s = profiler.summary()
    assert s["frames"] == 4
    if is_software_renderer(gl_ok):  # llvmpipe: said so, and CPU time around finish()
        assert not s["gpu_timers"] and "meaningless" in s["note"]
    timers = s["timers"]
    for name in ("ssao", "atmosphere", "tiles", "compose", "gpu_total", "cpu_total"):
        assert timers[name]["frames"] >= 3 and timers[name]["min"] > 0, name
    assert timers["shadowmap"]["frames"] == 0  # not run without --shadows
    assert timers["gpu_total"]["mean"] <= timers["cpu_total"]["mean"]


def test_gpu_query_path_double_buffered(gl_ok, shared_cache, embedded_source):  # noqa: F811
    """The timestamp banks, forced on where queries exist (llvmpipe has them, meaningless):
    each frame reads the previous frame's bank; the last is read after the run."""
    from shaderkit.renderer.gpu.profiler import FrameProfiler, profile_frames, profiled_pipeline
    from shaderkit.renderer.scene.settings import RenderSettings

    profiler = FrameProfiler(gl_ok, gpu=True)
    pipeline = profiled_pipeline(gl_ok, embedded_source, profiler, cache=shared_cache)
    try:
        assert not pipeline.profile  # no finish() per stage: the queries time the GPU
        profile_frames(pipeline, profiler, default_camera(), RenderSettings(), frames=5)
    finally:
        pipeline.release()
        profiler.release()
    t = profiler.timers
    read = len(t["gpu_total"].history) + profiler.dropped
    assert read == 5  # every frame's bank was either read or dropped, none waited on mid-run
    for name in ("atmosphere", "tiles", "compose"):
        assert len(t[name].history) == len(t["gpu_total"].history) and min(t[name].history) >= 0
    assert t["gpu_total"].history and t["gpu_total"].last >= t["tiles"].last
    assert len(t["cpu_geometry"].history) == 5 and len(t["cpu_total"].history) == 5


def test_stage_timers_nest_in_the_totals_and_json_has_every_stage(gl_ok, shared_cache, embedded_source):  # noqa: F811
    """Fallback (CPU) timers: per frame the GPU-group stages sum to gpu_total exactly, the
    CPU-only stages plus gpu_total fit inside cpu_total; with SSAO and shadows every stage of
    the original runs and the JSON summary names each with a full history."""
    from shaderkit.renderer.gpu.profiler import (
        GPU_TIMERS,
        TOTAL_TIMERS,
        FrameProfiler,
        profile_frames,
        profiled_pipeline,
    )
    from shaderkit.renderer.scene.settings import RenderSettings

    profiler = FrameProfiler(gl_ok, gpu=False)
    pipeline = profiled_pipeline(gl_ok, embedded_source, profiler, cache=shared_cache)
    try:
        profile_frames(pipeline, profiler, default_camera(), RenderSettings(ssao=True, csm=True), frames=3)
    finally:
        pipeline.release()
        profiler.release()
    summary = json.loads(json.dumps(profiler.summary()))
    timers = summary["timers"]
    assert set(GPU_TIMERS) | set(TOTAL_TIMERS) <= set(timers)
    cpu_only = [n for n, t in timers.items() if t["group"] == "CPU"]
    assert {"uniforms", "select", "readback"} <= set(cpu_only)
    for name, t in timers.items():
        assert t["frames"] == 3 and len(t["history"]) == 3 and t["min"] >= 0, name
    for frame in range(3):
        stages = sum(timers[n]["history"][frame] for n in GPU_TIMERS)
        assert stages == pytest.approx(timers["gpu_total"]["history"][frame], rel=1e-9)
        inner = timers["gpu_total"]["history"][frame] + sum(timers[n]["history"][frame] for n in cpu_only)
        assert inner <= timers["cpu_total"]["history"][frame] * 1.001


def test_cli_table_json_and_chart(tmp_path, capsys, jacksboro):  # noqa: F811
    from shaderkit.cli.render import profile_main

    chart = tmp_path / "profile.png"
    rc = profile_main(["--size", "96x54", "--frames", "3", "--json", "--out", str(chart)])
    out = capsys.readouterr()
    assert rc == 0, out.err
    summary = json.loads(out.out)
    assert summary["frames"] == 3 and summary["timers"]["cpu_total"]["frames"] == 3
    assert chart.stat().st_size > 1000 and chart.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc = profile_main(["--size", "96x54", "--frames", "2", "--out", str(chart)])
    out = capsys.readouterr()
    assert rc == 0 and "cpu_total" in out.out and "gpu_total" in out.out


@pytest.mark.parametrize("argv", [["--frames", "0"], ["--overlay", "all"], ["--size", "nope"]])
def test_cli_usage_errors(argv, capsys, tmp_path):
    from shaderkit.cli.render import profile_main

    assert profile_main(argv + ["--out", str(tmp_path / "p.png")]) == 2
    assert "error:" in capsys.readouterr().err

