"""``view``: the desktop viewer in real windows under Xvfb (a server per module, on a display
number it picks itself), plus its CPU parts (script, camera controller, panel) without GL.

Under CI=true a missing Xvfb or GL fails instead of skipping (``unavailable``).
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shaderkit.errors import UsageError
from shaderkit.renderer.scene.camera import Camera
from shaderkit.renderer.scene.settings import RenderSettings
from shaderkit.renderer.viewer.app import KEY_NAMES
from shaderkit.renderer.viewer.controls import MAX_PITCH_DEG, CameraController
from shaderkit.renderer.viewer.script import ScriptPlayer, parse_script
from shaderkit.renderer.viewer.state import Panel, ViewState, strip_effects
from tests.conftest import unavailable

pytestmark = pytest.mark.slow   # real windows under Xvfb: ~40 s, not in the fast loop

PROJECT = Path(__file__).resolve().parents[2]
SIZE = "320x180"


# -- the CPU parts -----------------------------------------------------------------------------

def test_script_parses_keys_drags_scrolls_and_orders_them():
    events = parse_script([{"frame": 4, "drag": [10, -5], "button": "right"}, {"frame": 1, "key": "shift+o"},
                           {"time": 0.5, "scroll": -2, "at": [3, 4]}, {"frame": 1, "key": "F6"}], KEY_NAMES)
    assert [(e.kind, e.frame, e.key, e.mods) for e in events[:3]] == [
        ("key", 1, "O", ("shift",)), ("key", 1, "F6", ()), ("drag", 4, "", ())]
    assert events[2].delta == (10.0, -5.0) and events[2].button == "right"
    assert events[3].time == 0.5 and events[3].delta == (0.0, -2.0) and events[3].at == (3.0, 4.0)
    player = ScriptPlayer(events)
    assert [e.key for e in player.due(1, 0.0)] == ["O", "F6"]
    assert [e.kind for e in player.due(1, 0.6)] == ["scroll"], "time events do not wait for frames"
    assert len(player) == 1


@pytest.mark.parametrize("data, message", [
    ({"frame": 1}, "JSON list"),
    ([{"frame": 1}], "exactly one of key, drag, scroll"),
    ([{"key": "O"}], "one of 'frame' or 'time'"),
    ([{"frame": -1, "key": "O"}], "frame must be an integer"),
    ([{"frame": 1, "key": "Hyper+O"}], "unknown modifier"),
    ([{"frame": 1, "key": "F13"}], "unknown key"),
    ([{"frame": 1, "drag": [1]}], "want [x, y]"),
    ([{"frame": 1, "drag": [1, 2], "button": "side"}], "button must be one of"),
    ([{"frame": 1, "key": "O", "wait": 1}], "unknown field"),
])
def test_bad_scripts_are_usage_errors_naming_the_event(data, message):
    with pytest.raises(UsageError) as err:
        parse_script(data, KEY_NAMES)
    assert message in str(err.value)


def _camera():
    return Camera(np.array([-9384995.43, 4372716.45, 5060.64]), np.array([-9375995.43, 4385716.45, 560.64]),
                  (320, 180))


def test_orbit_keeps_the_distance_to_the_pivot_and_never_turns_over():
    c = CameraController(_camera())
    pivot = c.target + np.array([100.0, -50.0, 0.0])
    before = np.linalg.norm(c.position - pivot)
    c.orbit(pivot, 120, 40)
    assert np.linalg.norm(c.position - pivot) == pytest.approx(before, rel=1e-12)
    for _ in range(50):
        c.orbit(pivot, 0, -200)   # drag far upwards: the pitch stops at the limit
    elevation = np.degrees(np.arcsin(c.forward[2]))
    assert abs(elevation) <= MAX_PITCH_DEG + 1e-6
    assert c.camera.position.dtype == np.float64


def test_zoom_moves_towards_the_point_and_pan_keeps_height():
    c = CameraController(_camera())
    point = c.target.copy()
    d0 = np.linalg.norm(c.position - point)
    c.zoom(point, 1)
    assert np.linalg.norm(c.position - point) == pytest.approx(0.8 * d0)
    c.zoom(point, -1)
    assert np.linalg.norm(c.position - point) == pytest.approx(d0)
    forward = c.forward
    c.pan(point, 50, 0)   # sideways: the view direction stays
    assert np.allclose(c.forward, forward)
    z = c.position[2]
    c.move(1, 0, 0, 1000.0)
    assert c.position[2] == pytest.approx(z) and np.allclose(c.forward, forward)


def test_fly_to_ends_exactly_at_the_preset():
    c = CameraController(_camera())
    goal_p, goal_t = c.position + np.array([5000.0, 0, 0]), c.target + np.array([5000.0, 0, 0])
    c.fly_to(goal_p, goal_t, now=0.0, seconds=1.0)
    assert c.update(0.5) and c.flying
    assert 0 < c.position[0] - _camera().position[0] < 5000
    assert c.update(1.0) and not c.flying
    assert np.array_equal(c.position, goal_p) and np.array_equal(c.target, goal_t)


def test_panel_switches_named_sets_and_back():
    state = ViewState()
    panel = Panel(state)
    base = strip_effects(RenderSettings(ssao=True, csm=True))
    assert not base.ssao and not base.csm
    panel.move(2)                     # AO
    panel.change(1)
    assert state.ssao == "original" and state.settings(base).ssao
    panel.change(1)
    assert state.ssao == "fixed" and state.settings(base).ssao_sample_guard
    panel.change(-2)
    assert state.ssao is None and state.settings(base) == base
    panel.move(-2)                    # time of day: from the fixed light to a date
    panel.change(2)
    assert state.day is not None and state.minutes == 13 * 60
    light = state.settings(base, lambda when: (float(when.hour), 0.0, -1.0, 0.0)).sun_light_dir
    assert light == (13.0, 0.0, -1.0, 0.0)


# -- windows under Xvfb --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def display():
    """An Xvfb server on a free display number (it picks one itself: -displayfd)."""
    if shutil.which("Xvfb") is None:
        unavailable("Xvfb not found (apt-get install xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(write)
    number = b""
    deadline = time.monotonic() + 10
    os.set_blocking(read, False)
    while time.monotonic() < deadline and not number.endswith(b"\n"):
        try:
            number += os.read(read, 16)
        except BlockingIOError:
            if proc.poll() is not None:
                break
            time.sleep(0.05)
    os.close(read)
    if not number.strip():
        proc.kill()
        reason = proc.stderr.read().decode(errors="replace")[-300:]
        proc.stderr.close()
        unavailable(f"Xvfb did not start: {reason}")
    yield f":{number.decode().strip()}"
    proc.terminate()
    proc.wait(10)
    proc.stderr.close()


def _env(display):
    return dict(os.environ, DISPLAY=display, PYTHONPATH=str(PROJECT))


def _command(*args):
    return [sys.executable, str(PROJECT / "cli.py"), "view", "--size", SIZE, "--no-hud", *args]


def _view(display, tmp_path, *args, script=None, timeout=60):
    if script is not None:
        (tmp_path / "script.json").write_text(json.dumps(script))
        args += ("--script", str(tmp_path / "script.json"))
    report = tmp_path / "report.json"
    run = subprocess.run(_command("--report", str(report), "--screenshot-dir", str(tmp_path), *args),
                         env=_env(display), cwd=tmp_path, capture_output=True, text=True, timeout=timeout,
                         check=False)
    if run.returncode != 0 and "cannot open" in run.stderr:
        unavailable(f"no GL window under Xvfb: {run.stderr.strip()[-300:]}")
    assert run.returncode == 0, run.stderr
    return run, json.loads(report.read_text())


def _png(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int16)


def test_viewer_draws_the_terrain_render_draws(display, tmp_path, gl_context):
    _, report = _view(display, tmp_path, "--frames", "3", "--screenshot", str(tmp_path / "shot.png"))
    shot = _png(tmp_path / "shot.png")
    assert shot.shape == (180, 320, 3) and report["frames"] == 3 and report["quit"] == "3 frames"
    # terrain, not a flat sky: many colours, and far more of them in the lower half
    assert len(np.unique(shot.reshape(-1, 3), axis=0)) > 1000
    subprocess.run([sys.executable, str(PROJECT / "cli.py"), "render", "--size", SIZE, "--out",
                    str(tmp_path / "render.png")], env=_env(display), cwd=tmp_path, check=True,
                   capture_output=True)
    rendered = _png(tmp_path / "render.png")
    top = slice(0, 140)   # render's attribution sits in the bottom-right corner
    same = np.mean(np.all(shot[top] == rendered[top], axis=-1))
    assert same > 0.99, f"the viewer's frame is render's frame ({same:.3f} of pixels equal)"


def test_scripted_input_moves_the_camera_and_switches_overlays(display, tmp_path, gl_context):
    script = [{"frame": 2, "key": "P"},
              {"frame": 3, "drag": [60, 0], "button": "left"}, {"frame": 4, "key": "P"},
              {"frame": 5, "scroll": 3, "at": [160, 120]}, {"frame": 6, "key": "P"},
              {"frame": 7, "drag": [0, 30], "button": "right"}, {"frame": 8, "key": "W"},
              {"frame": 9, "key": "O"}, {"frame": 10, "key": "P"}]
    _, report = _view(display, tmp_path, "--frames", "12", script=script)
    shots = [_png(tmp_path / f"view-{n:03d}.png") for n in range(1, 5)]
    for a, b in itertools.pairwise(shots):
        assert np.mean(np.any(a != b, axis=-1)) > 0.2, "each input changed the picture"
    cams = np.array(report["frame_cameras"])
    assert len(cams) == 12
    moved = [np.linalg.norm(cams[i + 1] - cams[i]) > 1.0 for i in range(11)]
    assert moved[2] and moved[4] and moved[6] and moved[7], "orbit, zoom, pan and W moved the camera"
    assert not moved[0] and not moved[8], "nothing else did"
    assert report["overlay"] == 1


@pytest.mark.slow
def test_home_key_flies_back_smoothly_and_u_prints_the_url_state(display, tmp_path, gl_context):
    from shaderkit.renderer.scene.urlstate import decode_query
    from shaderkit.renderer.terrain.geo import world_to_lat_lon_alt

    script = [{"frame": 1, "key": "W"}, {"frame": 2, "key": "D"}, {"frame": 3, "key": "0"},
              {"frame": 38, "key": "U"}]
    run, report = _view(display, tmp_path, "--frames", "39", script=script)
    cams = np.array(report["frame_cameras"])
    assert np.linalg.norm(cams[3] - cams[0]) > 100.0, "W and D moved the camera"
    assert np.allclose(cams[-1], cams[0], atol=1e-6), "0 flew back to the start"
    steps = np.linalg.norm(np.diff(cams[3:36], axis=0), axis=1)
    assert (steps > 0).sum() >= 25 and steps.max() < 0.5 * steps.sum(), "a smooth flight, not a jump"
    query = run.stdout.strip().splitlines()[-1]
    state = decode_query(query)
    lat, lon, alt = world_to_lat_lon_alt(cams[-1])
    assert state.campos.lat == pytest.approx(lat, abs=1e-6) and state.campos.lon == pytest.approx(lon, abs=1e-6)
    assert state.campos.alt == pytest.approx(alt, abs=0.5) and state.quality == 0.5
    assert "render --url" in run.stderr
    # pasted into render --url, it gives the same view (up to the URL's rounding of campos)
    subprocess.run([sys.executable, str(PROJECT / "cli.py"), "render", "--size", SIZE, "--url", query,
                    "--out", str(tmp_path / "url.png")], env=_env(display), check=True, capture_output=True)
    _, _ = _view(display, tmp_path, "--url", query, "--frames", "1", "--screenshot", str(tmp_path / "v.png"))
    same = np.mean(np.all(_png(tmp_path / "url.png")[:140] == _png(tmp_path / "v.png")[:140], axis=-1))
    assert same > 0.99, same


def test_on_demand_draws_nothing_while_nothing_changes(display, tmp_path, gl_context):
    # O late enough that the 3 continuous frames are drawn first on a loaded machine too
    script = [{"frame": 3, "key": "F6"}, {"time": 3.0, "key": "O"}]
    _, report = _view(display, tmp_path, "--quit-after", "4.0", script=script)
    times = report["frame_times"]
    assert report["frames"] == 5, times   # 3 continuous, 1 for F6 (the HUD says so), 1 for O
    assert times[3] < 2.6 and times[4] >= 3.0, f"no frame between F6 and O: {times}"
    assert report["quit"].startswith("--quit-after")


def test_escape_quits_cleanly(display, tmp_path, gl_context):
    run, report = _view(display, tmp_path, "--frames", "100", script=[{"frame": 2, "key": "Escape"}])
    assert report["frames"] == 2 and report["quit"] == "Escape"
    assert "quit (Escape) after 2 frames" in run.stderr


def test_panel_compiles_a_variant_once_and_switching_back_compiles_nothing(display, tmp_path, gl_context):
    script = [{"frame": 1, "key": "Tab"}, {"frame": 1, "key": "Down"}, {"frame": 1, "key": "Down"},
              {"frame": 2, "key": "Right"},            # AO original: new variants, compiled now
              {"frame": 4, "key": "Left"},             # AO off: the first variants again
              {"frame": 6, "key": "Right"}]            # AO original again: compiled already
    _, report = _view(display, tmp_path, "--frames", "8", script=script)
    compiles = [e for e in report["events"] if e["kind"] == "compile"]
    assert [e["frame"] for e in compiles] == [0, 2], compiles


class _Viewer:
    """A viewer process whose stderr lines are read as they come."""

    def __init__(self, display, tmp_path, *args):
        self.proc = subprocess.Popen(_command("--screenshot-dir", str(tmp_path), *args), env=_env(display),
                                     cwd=tmp_path, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)
        self._reader.join(10)
        self.proc.stderr.close()

    def _read(self):
        for line in self.proc.stderr:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    _eof = False

    def wait_for(self, text: str, start: int = 0, timeout: float = 20.0) -> tuple[int, float]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for i in range(start, len(self.lines)):
                    if text in self.lines[i]:
                        return i, time.monotonic()
                if time.monotonic() >= deadline or self._eof:
                    raise AssertionError(f"no {text!r} in:\n" + "\n".join(self.lines))
                self._cond.wait(0.2)

    def snap(self) -> np.ndarray:
        start = len(self.lines)
        self.proc.send_signal(signal.SIGUSR1)
        i, _ = self.wait_for("view: screenshot ", start)
        return _png(self.lines[i].split("view: screenshot ", 1)[1])


def _edit(path: Path, old: str, new: str) -> int:
    lines = path.read_text().splitlines(keepends=True)
    for i, line in enumerate(lines):
        if old in line:
            lines[i] = line.replace(old, new)
            path.write_text("".join(lines))
            return i + 1
    raise AssertionError(f"{old!r} not in {path}")


def break_fix_and_quit(viewer, compose: Path, swapped, original) -> int:
    """After the channel-swap edit of compose.frag: a broken edit shows the red error box and
    keeps the last good picture, the fix brings the original back, SIGTERM quits cleanly.
    Returns the broken line (for the report's mapped error)."""
    mark = len(viewer.lines)
    line = _edit(compose, "out_color = vec4(colour.bgr, 1.0);", "out_color = vec4(colour_missing, 1.0);")
    viewer.wait_for("shader error", mark)
    broken = viewer.snap()
    box = broken[-40:]
    assert np.mean((box[..., 0] > 100) & (box[..., 1] < 60)) > 0.3, "a red error box at the bottom"
    assert np.array_equal(broken[:60], swapped[:60]), "the last good program keeps drawing"

    mark = len(viewer.lines)
    _edit(compose, "out_color = vec4(colour_missing, 1.0);", "out_color = vec4(colour, 1.0);")
    viewer.wait_for("reloaded compose", mark)
    assert np.array_equal(viewer.snap(), original), "fixed: the error is gone, the picture is back"

    viewer.proc.send_signal(signal.SIGTERM)
    assert viewer.proc.wait(20) == 0
    viewer.wait_for("quit (SIGTERM)")
    return line


@pytest.mark.slow
def test_a_saved_shader_shows_within_a_second_and_a_broken_one_shows_its_error(display, tmp_path, gl_context):
    from shaderkit.resources import bundled_shader_root

    shaders = tmp_path / "shaders"
    shutil.copytree(bundled_shader_root(), shaders, ignore=shutil.ignore_patterns("__pycache__", "__init__.py"))
    compose = shaders / "compose.frag"
    viewer = _Viewer(display, tmp_path, "--shaders", str(shaders), "--report", str(tmp_path / "report.json"))
    try:
        viewer.wait_for("view: ready")
        viewer.wait_for("compiled 3 program(s)")
        original = viewer.snap()

        mark = len(viewer.lines)
        saved = time.monotonic()
        _edit(compose, "out_color = vec4(colour, 1.0);", "out_color = vec4(colour.bgr, 1.0);")
        _, seen = viewer.wait_for("reloaded compose", mark)
        swapped = viewer.snap()
        assert seen - saved < 1.0, f"save to swap took {seen - saved:.2f} s"
        assert np.array_equal(swapped, original[..., ::-1]), "the new compose draws (channels swapped)"

        line = break_fix_and_quit(viewer, compose, swapped, original)
    finally:
        viewer.close()
    report = json.loads((tmp_path / "report.json").read_text())
    failed = [e for e in report["events"] if e["kind"] == "reload" and e["failed"]]
    assert failed and any(f"compose.frag:{line}:" in text and "colour_missing" in text
                          for text in failed[0]["failed"].values())
    ok = [e for e in report["events"] if e["kind"] == "reload" and not e["failed"]]
    assert ok[-1]["compiled"] == 0, "back to the first text: its program was still cached"


# -- streamed tiles --------------------------------------------------------------------------------
_SLOW_VIEW = '''
import runpy, sys, time
from shaderkit.renderer.viewer import app

class Slow:
    """The scene's real source, each fetch {delay} s slower."""
    def __init__(self, source): self.source = source
    def __getattr__(self, name): return getattr(self.source, name)
    def fetch(self, tile):
        time.sleep({delay})
        return self.source.fetch(tile)

build = app.build_scene
app.build_scene = lambda *a, **k: (lambda s, *rest: (Slow(s), *rest))(*build(*a, **k))
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''


FIRST_FRAME_S = 0.5   # from the window (and GL) open to the first frame swapped, llvmpipe, 320x180


def test_streamed_tiles_never_stall_a_frame_and_arrivals_redraw_on_demand(display, tmp_path, gl_context):
    """A source 0.3 s per fetch: the first frame is shown at once, and after zooming in frames
    draw at once while the new tiles load (on demand, each arrival draws a frame); the last one
    is complete, as render's."""
    wrapper = tmp_path / "slow_view.py"
    wrapper.write_text(_SLOW_VIEW.format(delay=0.3))
    (tmp_path / "script.json").write_text(json.dumps([{"frame": 1, "scroll": 3}]))
    report = tmp_path / "report.json"
    run = subprocess.run([sys.executable, str(wrapper), *_command(
        "--on-demand", "--quit-after", "8", "--report", str(report), "--script", str(tmp_path / "script.json"),
        "--screenshot", str(tmp_path / "shot.png"))[1:]], env=_env(display), cwd=tmp_path,
        capture_output=True, text=True, timeout=90, check=False)
    if run.returncode != 0 and "cannot open" in run.stderr:
        unavailable(f"no GL window under Xvfb: {run.stderr.strip()[-300:]}")
    assert run.returncode == 0, run.stderr
    doc = json.loads(report.read_text())
    pending, ms = doc["frame_pending"], doc["frame_ms"]
    # the first frame does not wait for tiles: shown at once (the sky, 2.4 s later when it waited)
    assert pending[0] > 0 and doc["frame_times"][0] < FIRST_FRAME_S, (doc["frame_times"][:2], pending)
    assert pending[1] > 0 and pending[-1] == 0, pending
    streamed = [m for m, p in zip(ms, pending) if p]
    # a frame that waited would take a fetch (300 ms) at least, every time: the median says so;
    # the max only bounds what a loaded machine adds to one frame
    assert streamed and statistics.median(streamed) < 250 and max(streamed) < 1000, \
        f"frames waited on tiles: {ms} ({pending})"
    assert doc["frames"] >= 2 + 3, f"on demand, tile arrivals drew frames: {pending}"
    assert doc["frames"] == len(pending)
