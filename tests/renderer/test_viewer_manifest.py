"""programs.toml edited while the viewer runs: the program cache adopts a new manifest all or
nothing (GL, no window), the view follows its defaults and sets (CPU), and in a real window
under Xvfb a default edit shows without a restart, a broken manifest shows its error over the
last good picture until fixed, and a new set reaches the panel's lists."""

from __future__ import annotations

import json
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

from shaderkit.programs import ManifestError, load_manifest
from shaderkit.renderer.gpu.program_cache import ProgramCache
from shaderkit.renderer.scene.settings import RenderSettings
from shaderkit.renderer.viewer.manifest_live import (
    SETTINGS_DEFAULTS,
    check_for_renderer,
    follow_manifest,
    manifest_defaults,
)
from shaderkit.renderer.viewer.state import Choices, Panel, ViewState
from shaderkit.resources import bundled_shader_root
from tests.renderer.test_viewer import _png, _view, _Viewer, display  # noqa: F401 - a fixture

NORMAL_MODE_DEFAULT = ("[axes.NORMAL_MODE]\nvalues = [0, 1]\ndefault = 1\n",
                       "[axes.NORMAL_MODE]\nvalues = [0, 1]\ndefault = 0\n")
NEW_SET = ('\n[sets.ssao.mine]\ndoc = "a small kernel"\n'
           'axes = { SSAO_ENABLED = 1, SSAO_KERNEL_SIZE = 8 }\n')


@pytest.fixture
def shaders(tmp_path) -> Path:
    root = tmp_path / "shaders"
    shutil.copytree(bundled_shader_root(), root, ignore=shutil.ignore_patterns("__pycache__", "__init__.py"))
    return root


def _replace(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) == 1, f"{old!r} is not once in {path}"
    path.write_text(text.replace(old, new))


def _line_of(path: Path, text: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if text in line)


# -- the view under a new manifest (CPU) ---------------------------------------------------------

def test_axes_at_the_default_follow_it_and_what_is_gone_falls_back(shaders):
    toml = shaders / "programs.toml"
    old = load_manifest(str(toml))
    _replace(toml, NORMAL_MODE_DEFAULT[0], NORMAL_MODE_DEFAULT[1])
    _replace(toml, "values = [1, 2, 3, 4]\ndefault = 4", "values = [1, 2, 4]\ndefault = 4")  # SHADOW_CASCADES
    _replace(toml, '[sets.ssao.horizon]', '[sets.ssao.horizon_slices]')
    new = load_manifest(str(toml))
    base = RenderSettings(curtain_mode=2, shadow_cascades=3)     # given on the command line
    state = ViewState(ssao="horizon", shadows="fixed", overlay=0)
    choices = Choices(new.scenes)
    base, notes = follow_manifest(base, state, manifest_defaults(old), new, choices)
    assert base.normal_mode == 0, "at the old default: follows the new one"
    assert base.curtain_mode == 2, "a value of its own is kept"
    assert base.shadow_cascades == 4, "a value the manifest no longer has: its default"
    assert state.ssao is None and state.shadows == "fixed"
    assert notes == ["NORMAL_MODE default 1 -> 0", "SHADOW_CASCADES 3 is gone: back to its default 4",
                     "set ssao.horizon is gone: ssao off"]
    assert choices.sets("ssao") == ("original", "fixed", "horizon_slices")
    # at start-up the command line's values are RenderSettings' defaults: the same rule
    start, _ = follow_manifest(RenderSettings(), ViewState(), SETTINGS_DEFAULTS, new, choices)
    assert start.normal_mode == 0 and start.curtain_mode == 1


def test_a_new_set_is_on_the_panel_and_in_the_frame(shaders):
    toml = shaders / "programs.toml"
    toml.write_text(toml.read_text() + NEW_SET)
    choices = Choices(load_manifest(str(toml)).scenes)
    state = ViewState()
    panel = Panel(state, choices)
    panel.move(2)                                   # the AO row
    panel.change(-1)                                # off -> the last set
    assert state.ssao == "mine"
    settings = state.settings(RenderSettings(), None, choices)
    assert settings.ssao and settings.ssao_kernel == 8


def test_the_renderer_refuses_sets_it_cannot_draw(shaders):
    toml = shaders / "programs.toml"
    text = toml.read_text()
    toml.write_text(text.replace("\n[toggles]\n", '\n[axes.FOG_MODE]\nvalues = [0, 1]\ndefault = 0\n\n[toggles]\n')
                    + '\n[sets.fog.thick]\naxes = { FOG_MODE = 1 }\n')
    with pytest.raises(ManifestError, match="no setting for axis FOG_MODE") as err:
        check_for_renderer(load_manifest(str(toml)), RenderSettings())
    assert err.value.site.line == _line_of(toml, "[sets.fog.thick]")
    toml.write_text(text + '\n[sets.ssao.typo]\naxes = { SSAO_KERNEL = 8 }\n')
    with pytest.raises(ManifestError, match="unknown axis SSAO_KERNEL") as err:
        load_manifest(str(toml))
    assert (err.value.site.line, err.value.site.column) == (_line_of(toml, "SSAO_KERNEL = 8"), 10)


# -- ProgramCache.adopt_manifest (GL, no window) --------------------------------------------------

@pytest.mark.gl
def test_adopting_keeps_valid_keys_relinks_changed_texts_and_drops_the_rest(gl_context, shaders):
    toml = shaders / "programs.toml"
    cache = ProgramCache(gl_context, str(toml))
    try:
        tile, compose, sky = cache.get("tile"), cache.get("compose"), cache.get("atmosphere_bg")
        big = cache.get("ssao", {"SSAO_KERNEL_SIZE": 64})
        tile_program, compiles = tile.program, cache.stats.compiles
        sky_text = (shaders / "atmosphere_bg.frag").read_text()
        (shaders / "sky2.frag").write_text(sky_text.replace("vec3(0.46, 0.52, 0.38)", "vec3(0.9, 0.2, 0.1)"))
        _replace(toml, NORMAL_MODE_DEFAULT[0], NORMAL_MODE_DEFAULT[1])
        _replace(toml, "values = [8, 16, 32, 64]", "values = [8, 16, 32]")
        _replace(toml, 'fragment = "atmosphere_bg.frag"', 'fragment = "sky2.frag"')
        report = cache.adopt_manifest(str(toml))
        assert report.ok and report.compiled == 1 and cache.stats.compiles == compiles + 1
        assert set(report.kept) == {tile.key, compose.key}
        assert report.relinked == [sky.key] and sky.generation == 1
        assert list(report.dropped) == [big.key] and "not one of its values" in report.dropped[big.key]
        assert cache.manifest.axes["NORMAL_MODE"].default == 0 and big.key not in cache.handles
        # the keys still valid keep their handles and programs; the new default is a new variant
        assert cache.get("tile", {"NORMAL_MODE": 1}) is tile and tile.program is tile_program
        assert cache.stats.compiles == compiles + 1
        assert cache.get("tile").key.defines["NORMAL_MODE"] == 0 and cache.stats.compiles == compiles + 2
        # back to the first manifest: every text was compiled before, nothing is linked
        _replace(toml, 'fragment = "sky2.frag"', 'fragment = "atmosphere_bg.frag"')
        again = cache.adopt_manifest(str(toml))
        assert again.ok and again.compiled == 0 and again.relinked == [sky.key]
        assert gl_context.error == "GL_NO_ERROR"
    finally:
        cache.release()


@pytest.mark.gl
def test_adopting_is_all_or_nothing(gl_context, shaders):
    toml = shaders / "programs.toml"
    cache = ProgramCache(gl_context, str(toml))
    try:
        handles = [cache.get("tile"), cache.get("compose"), cache.get("atmosphere_bg")]
        programs, manifest = [h.program for h in handles], cache.manifest
        compose = (shaders / "compose.frag").read_text()
        (shaders / "broken.frag").write_text(compose.replace("out_color = vec4(colour, 1.0);",
                                                             "out_color = vec4(colour_missing, 1.0);"))
        _replace(toml, NORMAL_MODE_DEFAULT[0], NORMAL_MODE_DEFAULT[1])
        _replace(toml, 'fragment = "compose.frag"', 'fragment = "broken.frag"')
        report = cache.adopt_manifest(str(toml))
        assert not report.ok and "colour_missing" in report.failed[handles[1].key]
        assert "broken.frag:" in report.failed[handles[1].key], "the mapped error: file:line"
        assert cache.manifest is manifest and [h.program for h in handles] == programs
        assert cache.get("tile") is handles[0], "the old manifest still answers"
        assert not cache.errors
        assert gl_context.error == "GL_NO_ERROR"
    finally:
        cache.release()


# -- the viewer (Xvfb) -----------------------------------------------------------------------------

def _events(report, kind):
    return [e for e in report["events"] if e["kind"] == kind]


def _stop(viewer) -> None:
    viewer.proc.send_signal(signal.SIGTERM)
    assert viewer.proc.wait(30) == 0
    viewer.wait_for("quit (SIGTERM)")


def _start(screen, tmp_path, shaders) -> _Viewer:
    viewer = _Viewer(screen, tmp_path, "--shaders", str(shaders), "--report", str(tmp_path / "report.json"))
    viewer.wait_for("view: ready", timeout=60)
    viewer.wait_for("compiled 3 program(s)", timeout=60)
    return viewer


@pytest.mark.slow
def test_an_edited_axis_default_shows_without_a_restart(display, tmp_path, shaders, gl_context):  # noqa: F811
    toml = shaders / "programs.toml"
    viewer = _start(display, tmp_path, shaders)
    try:
        original = viewer.snap()
        mark = len(viewer.lines)
        _replace(toml, NORMAL_MODE_DEFAULT[0], NORMAL_MODE_DEFAULT[1])
        viewer.wait_for("programs.toml adopted", mark, timeout=60)
        live = viewer.snap()
        _stop(viewer)
    finally:
        viewer.close()
    assert np.mean(np.any(live != original, axis=-1)) > 0.05, "per-fragment normals: another picture"
    report = json.loads((tmp_path / "report.json").read_text())
    [adopted] = _events(report, "manifest")
    assert adopted["ok"] and adopted["notes"] == ["NORMAL_MODE default 1 -> 0"]
    assert adopted["linked"] == 1 and adopted["compiled"] == 0 and adopted["relinked"] == []
    assert [k.split("[")[0] for k in adopted["new"]] == ["tile"], "only tile's text changed"
    assert len(adopted["kept"]) == 3 and not adopted["dropped"]
    assert [e["programs"] for e in _events(report, "compile")] == [3], "no compile after the adoption"
    # the picture a restart on the edited manifest draws
    _, _ = _view(display, tmp_path, "--shaders", str(shaders), "--frames", "2", "--screenshot",
                 str(tmp_path / "restart.png"))
    restart = _png(tmp_path / "restart.png")
    assert np.mean(np.all(restart == live, axis=-1)) > 0.99


@pytest.mark.slow
def test_a_broken_manifest_shows_its_error_and_keeps_the_picture(display, tmp_path, shaders, gl_context):  # noqa: F811
    toml = shaders / "programs.toml"
    good = toml.read_text()
    viewer = _start(display, tmp_path, shaders)
    try:
        original = viewer.snap()
        mark = len(viewer.lines)
        toml.write_text(good.replace("[axes.NORMAL_MODE]\nvalues = [0, 1]\ndefault = 1",
                                     "[axes.NORMAL_MODE]\nvalues = [0, 1]\ndefault = = 0"))
        viewer.wait_for("manifest error", mark, timeout=60)
        broken = viewer.snap()
        box = broken[-40:]
        assert np.mean((box[..., 0] > 100) & (box[..., 1] < 60)) > 0.3, "a red error box at the bottom"
        assert np.array_equal(broken[:60], original[:60]), "the last good manifest keeps drawing"

        mark = len(viewer.lines)
        toml.write_text(good + "\n[sets.ssao.typo]\naxes = { SSAO_KERNEL = 8 }\n")
        viewer.wait_for("manifest error", mark, timeout=60)

        mark = len(viewer.lines)
        toml.write_text(good)
        viewer.wait_for("programs.toml adopted", mark, timeout=60)
        assert np.array_equal(viewer.snap(), original), "fixed: the error is gone, the picture is back"
        _stop(viewer)
    finally:
        viewer.close()
    report = json.loads((tmp_path / "report.json").read_text())
    toml_error, set_error, fixed = _events(report, "manifest")
    line = _line_of(toml, "[axes.NORMAL_MODE]") + 2
    assert not toml_error["ok"] and f"programs.toml:{line}:" in toml_error["error"]
    assert "malformed TOML" in toml_error["error"]
    assert not set_error["ok"] and "unknown axis SSAO_KERNEL (did you mean SSAO_KERNEL_SIZE?)" in set_error["error"]
    assert f"programs.toml:{len(good.splitlines()) + 3}:10" in set_error["error"]
    assert fixed["ok"] and fixed["linked"] == 0 and not report["errors"] and report["manifest"]["error"] is None


@pytest.mark.slow
def test_a_new_set_reaches_the_panel(display, tmp_path, shaders, gl_context):  # noqa: F811
    toml = shaders / "programs.toml"
    viewer = _start(display, tmp_path, shaders)
    try:
        mark = len(viewer.lines)
        toml.write_text(toml.read_text() + NEW_SET)
        viewer.wait_for("programs.toml adopted", mark, timeout=60)
        _stop(viewer)
    finally:
        viewer.close()
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["panel"]["choices"]["ssao"] == ["original", "fixed", "horizon", "mine"]
    [adopted] = _events(report, "manifest")
    assert adopted["ok"] and adopted["linked"] == 0 and adopted["notes"] == []


@pytest.mark.slow
def test_a_default_whose_variant_fails_is_not_adopted_until_the_shader_is_fixed(
        display, tmp_path, shaders, gl_context):  # noqa: F811
    """The new default's tile variant (per-fragment normals) does not compile: the old manifest
    keeps drawing with the mapped error shown; the shader's fix retries the manifest."""
    toml, tile = shaders / "programs.toml", shaders / "tile.frag"
    good = "normalize(cross(dFdx(var_pos_cws), dFdy(var_pos_cws)))"
    _replace(tile, good, good.replace("dFdx(var_pos_cws)", "dFdx(var_pos_missing)"))
    line = _line_of(tile, "var_pos_missing")
    viewer = _start(display, tmp_path, shaders)
    try:
        original = viewer.snap()
        mark = len(viewer.lines)
        _replace(toml, NORMAL_MODE_DEFAULT[0], NORMAL_MODE_DEFAULT[1])
        viewer.wait_for("manifest error", mark, timeout=60)
        assert np.array_equal(viewer.snap()[:60], original[:60]), "the old manifest keeps drawing"
        mark = len(viewer.lines)
        _replace(tile, good.replace("dFdx(var_pos_cws)", "dFdx(var_pos_missing)"), good)
        viewer.wait_for("programs.toml adopted", mark, timeout=60)
        fixed = viewer.snap()
        _stop(viewer)
    finally:
        viewer.close()
    assert np.mean(np.any(fixed != original, axis=-1)) > 0.05
    report = json.loads((tmp_path / "report.json").read_text())
    failed, adopted = _events(report, "manifest")
    assert not failed["ok"] and f"tile.frag:{line}:" in failed["error"] and "var_pos_missing" in failed["error"]
    assert adopted["ok"] and adopted["notes"] == ["NORMAL_MODE default 1 -> 0"] and not report["errors"]
