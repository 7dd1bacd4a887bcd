"""``cli.py bench browser`` (/view in Chromium against ``render``) runs, its stdout is pure JSON,
and a hot reload of compose.frag moves only the manifest and that one blob (no tile, no module).
Through the command line: tests import nothing from benchmarks/."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import unavailable
from tests.server.conftest import chromium_path

pytestmark = [pytest.mark.browser, pytest.mark.gl, pytest.mark.slow]

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def test_bench_browser_runs_and_a_hot_reload_moves_one_blob(austria_dem_path, tmp_path):
    if chromium_path() is None:
        unavailable("chromium is not installed (apt-get install chromium)")
    env = {**os.environ, "SHADERKIT_BENCH_RESULTS": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, str(PROJECT_ROOT / "cli.py"), "bench", "browser", "--edits", "2", "--rounds", "1",
         "--frames", "2", "--size", "160x90", "--dem", str(austria_dem_path), "--json"],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.splitlines()
    out = json.loads(line)
    assert out == json.loads((tmp_path / "browser.json").read_text())
    assert out["save_to_pixel"]["seen"] == 2 and out["save_to_pixel"]["lost"] == 0, out["save_to_pixel"]
    assert out["save_to_pixel"]["stages"]["save->pixel"]["p50_ms"] > 0
    assert "SwiftShader" in out["page"]["driver"]["renderer"] and "llvmpipe" in out["render"]["driver"]
    assert out["frame_time"]["swiftshader_over_llvmpipe_draw"] > 0
    first = out["first_view"]["bytes"]["by_kind"]
    assert first["tiles"]["requests"] > 0 and first["modules"]["requests"] >= 5 and first["blobs"]["requests"] >= 3
    reload = out["hot_reload_bytes"]["by_kind_median_requests"]
    assert reload.get("blobs") == 1 and reload.get("manifest") == 1, reload
    assert not reload.get("tiles") and not reload.get("modules") and not reload.get("page"), reload


def test_bench_pipeline_browser_times_both_pipelines_on_both_renderers(austria_dem_path, tmp_path):
    if chromium_path() is None:
        unavailable("chromium is not installed (apt-get install chromium)")
    env = {**os.environ, "SHADERKIT_BENCH_RESULTS": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, str(PROJECT_ROOT / "cli.py"), "bench", "pipeline", "--browser", "--reps", "1",
         "--presets", "grossglockner", "--size", "160x90", "--dem", str(austria_dem_path), "--no-plots", "--json"],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out == json.loads((tmp_path / "pipeline_browser.json").read_text())
    (run,) = out["runs"]
    assert "SwiftShader" in out["page_driver"]["renderer"] and "llvmpipe" in run["render_driver"]
    assert run["tiles"]["page"] > 0 and run["tiles"]["render"] > 0
    assert {"forward phong", "deferred phong", "ssao horizon", "shadows raymarch"} <= set(run["configs"])
    for label, config in run["configs"].items():
        stages = set(config["swiftshader"]["stages"])
        effects = {name for name, words in (("ssao", ("ssao", "horizon")), ("shadows", ("shadows", "raymarch")))
                   if any(w in label for w in words)}
        assert stages == ({"atmosphere", "background", "geometry", "present"} if label.startswith("forward")
                          else {"atmosphere", "geometry", "compose"} | effects), (label, stages)
        assert config["swiftshader"]["draw"]["ms"] > 0 and config["llvmpipe"]["draw"]["ms"] > 0
        assert ("background" in config["llvmpipe"]["stages"]) == label.startswith("forward"), (label, config)
    assert run["forward_vs_deferred_page"]["max_steps"] <= 2       # the same shading (test_view_forward.py)
    assert run["heightmap_build_ms"]["swiftshader"] > 0 and run["heightmap_build_ms"]["llvmpipe"] > 0
