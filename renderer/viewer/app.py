"""The desktop viewer: a glfw window running the deferred pipeline of ``render`` (``cli.py view``).

::

    glfw window (GL 3.3 core, EGL where the driver offers it) -> moderngl context on it
    loop:  inputs (glfw callbacks, or --script events through the same handlers)
           -> frame boundary: shader edits (watched files or a served bundle) staged and swapped
           -> camera flight step -> if continuous, or anything changed: Pipeline.render
           -> the frame as a texture on the window, the text overlay blended over it -> swap
    on demand (F6): no frame is drawn while nothing changes; the loop sleeps in
    glfwWaitEventsTimeout and is woken by input, the file watcher or a timer.

Hotkeys: mouse left drag orbits about the picked point, right drag pans, wheel zooms towards
the cursor; WASD / arrows move, PageUp / PageDown rise and sink; 1..9 fly to the presets in
the data, 0 back to the start; O / Shift+O cycle the overlays; Tab the parameter panel (its
keys: Up/Down, Left/Right); F5 reloads every shader from disk; F6 continuous / on demand;
F8 statistics; H the HUD; P a screenshot; U prints the URL state (``render --url``); Esc quits.
SIGTERM (and closing the window) quit cleanly too; SIGUSR1 saves a screenshot as P does (for automation).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import re
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from shaderkit.errors import ShaderkitError, UsageError
from shaderkit.renderer.render import DEFAULT_ZONE, PRESET_ZONES, SceneRequest, build_scene
from shaderkit.renderer.scene.presets import preset, preset_names
from shaderkit.renderer.scene.settings import RenderSettings

from .controls import CameraController
from .hud import ERROR_BG, ERROR_FG, Block, render_overlay
from .script import ScriptEvent, ScriptPlayer
from .state import Panel, ViewState, strip_effects

LOG = logging.getLogger("shaderkit.renderer.viewer")
MESSAGE_S = 4.0          # how long a note (screenshot saved, reloaded, compiled) stays in the HUD
HUD_REFRESH_S = 0.25     # the frame-rate text changes at most this often
IDLE_WAIT_S = 0.1        # on demand: the longest sleep (SIGTERM and a served bundle are seen then)
SCRIPT_DT = 1.0 / 30.0   # with --script, animation time advances this much per frame

KEY_NAMES = ([chr(c) for c in range(ord("A"), ord("Z") + 1)] + [str(d) for d in range(10)]
             + [f"F{n}" for n in range(1, 13)]
             + ["Escape", "Tab", "Space", "Enter", "Left", "Right", "Up", "Down", "PageUp", "PageDown",
                "Home", "End", "Backspace", "Minus", "Equal"])
_GLFW_KEY = {"Escape": "ESCAPE", "Tab": "TAB", "Space": "SPACE", "Enter": "ENTER", "Left": "LEFT",
             "Right": "RIGHT", "Up": "UP", "Down": "DOWN", "PageUp": "PAGE_UP", "PageDown": "PAGE_DOWN",
             "Home": "HOME", "End": "END", "Backspace": "BACKSPACE", "Minus": "MINUS", "Equal": "EQUAL"}

_PRESENT_VS = """#version 330
out vec2 uv;
void main() {
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    uv = vec2(p.x * 0.5 + 0.5, 0.5 - p.y * 0.5);   // images are top row first
    gl_Position = vec4(p, 0.0, 1.0);
}
"""
_PRESENT_FS = """#version 330
uniform sampler2D image;
in vec2 uv;
out vec4 colour;
void main() { colour = texture(image, uv); }
"""


@dataclass
class ViewerOptions:
    size: tuple[int, int] = (1280, 720)
    frames: int | None = None            # quit after drawing this many frames
    screenshot: str | None = None        # the last frame drawn, as PNG, on exit
    script: list = field(default_factory=list)   # ScriptEvents
    quit_after: float | None = None      # seconds
    report: str | None = None            # JSON: frames, their times, reloads, compiles, errors
    shader_root: str | None = None       # programs.toml's folder (default: the shipped shaders)
    watch_url: str | None = None         # a running `serve` (or static bundle): reload from it
    watch_files: bool = True             # else: watch shader_root on disk
    continuous: bool = True              # F6 toggles
    hud: bool = True
    panel: bool = False
    stats: bool = False
    effects: dict = field(default_factory=dict)   # group -> set name or None (initial panel state)
    overlay: int | None = None           # OVERLAY_MODE (None: the settings', e.g. from --url)
    screenshot_dir: str = "."
    title: str = "shaderkit view"


class _Quit(Exception):
    pass


class Viewer:
    def __init__(self, settings: RenderSettings, request: SceneRequest, options: ViewerOptions,
                 log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)):
        self.options = options
        self.log = log
        self.request = SceneRequest(**{**request.__dict__, "size": options.size})
        self.source, self.preset_name, camera, settings = build_scene(settings, self.request, log=log)
        self.zone = self.request.tz or PRESET_ZONES.get(self.preset_name, DEFAULT_ZONE)
        self.base = strip_effects(settings)
        effects = options.effects
        overlay = settings.overlay if options.overlay is None else options.overlay
        self.state = ViewState(overlay=overlay, quality=settings.quality, zone=self.zone,
                               ssao=effects.get("ssao"), shadows=effects.get("shadows"),
                               height_lines=effects.get("height_lines"))
        date_text = self._date_text()
        if date_text:
            from shaderkit.renderer.scene.sun import parse_time

            aware = re.search(r"(Z|[+-]\d\d:?\d\d)$", date_text.strip())
            self.state.set_when(parse_time(date_text.strip(), None if aware else self.zone))
        self.panel = Panel(self.state)
        self.panel.visible = options.panel
        self.controller = CameraController(camera)
        self.home = (camera.position.copy(), camera.target.copy())
        self.slots = self._preset_slots()
        self.script = ScriptPlayer(options.script)
        self.scripted = bool(options.script)
        # loop state
        self.continuous = options.continuous
        self.show_hud, self.show_stats = options.hud, options.stats
        self.dirty = True
        self.frames = 0
        self.frame_times: list[float] = []          # perf_counter when each frame was shown
        self.frame_ms: deque = deque(maxlen=60)
        self.frame_cameras: list = []               # camera position of each frame (the report)
        self.events: list[dict] = []                # the report's log: reloads, compiles, errors
        self.messages: deque = deque(maxlen=4)      # (until, text)
        self._stop_reason: str | None = None
        self._seen_axes: set = set()
        self._screenshot_next: str | None = None
        self._drag = None                            # (button, last x, last y, pivot)
        self._cursor = (options.size[0] / 2, options.size[1] / 2)
        self._mods: set = set()
        self._overlay_key = None
        self._overlay_tex = None
        self._hud_time = 0.0
        self._sun_cache: dict = {}
        self._start = None
        self._anim_time = 0.0
        self._reload_started: float | None = None
        self.window = None
        self._good_state = None
        self._variant_error: str | None = None

    def _restore(self, state: ViewState) -> None:
        for f in dataclasses.fields(ViewState):
            setattr(self.state, f.name, getattr(state, f.name))

    # -- set-up --------------------------------------------------------------------------------
    def _date_text(self) -> str | None:
        """The time the sun is at, as render takes it: --date, else the preset's default time
        (where the render module has one and the fixed light was not asked for); a --url
        state keeps its own light."""
        from shaderkit.renderer import render

        if self.request.url:
            return None
        if self.request.date:
            return self.request.date
        if not getattr(self.request, "fixed_light", True) and hasattr(render, "default_date"):
            return render.default_date(self.preset_name)
        return None

    def _preset_slots(self) -> list[str]:
        """Presets inside the data (all of them for a worldwide source), the start preset first."""
        from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

        coverage = getattr(self.source, "coverage", None)
        names = []
        for name in preset_names():
            x, y, _ = lat_lon_alt_to_world(*preset(name).point)
            if coverage is None or (coverage.xmin <= x <= coverage.xmax and coverage.ymin <= y <= coverage.ymax):
                names.append(name)
        if self.preset_name in names:
            names.remove(self.preset_name)
        return ([self.preset_name] + names)[:9]

    def _open_window(self):
        import glfw

        errors = []
        glfw.set_error_callback(lambda code, text: errors.append(
            text.decode(errors="replace") if isinstance(text, bytes) else str(text)))
        if not glfw.init():
            raise ShaderkitError("cannot open a window: " + (errors[-1] if errors else "glfw init failed")
                                 + " (no display? set DISPLAY, e.g. run under Xvfb)")
        w, h = self.options.size
        window = None
        for api in ("egl", "native"):   # EGL: the same GL entry points as the headless renderer
            glfw.default_window_hints()
            glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
            glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
            glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
            glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
            if api == "egl":
                glfw.window_hint(glfw.CONTEXT_CREATION_API, glfw.EGL_CONTEXT_API)
            window = glfw.create_window(w, h, self.options.title, None, None)
            if window:
                break
        if not window:
            glfw.terminate()
            raise ShaderkitError("cannot open a GL 3.3 window: " + (errors[-1] if errors else "unknown error"))
        glfw.make_context_current(window)
        glfw.swap_interval(0)
        self.window = window
        glfw.set_key_callback(window, self._glfw_key)
        glfw.set_mouse_button_callback(window, self._glfw_button)
        glfw.set_cursor_pos_callback(window, self._glfw_cursor)
        glfw.set_scroll_callback(window, self._glfw_scroll)
        glfw.set_framebuffer_size_callback(window, lambda *_: self._touch())
        glfw.set_window_refresh_callback(window, lambda *_: self._touch())
        glfw.set_window_close_callback(window, lambda *_: self._quit("window closed"))
        return window

    def _open_gl(self):
        import moderngl

        from shaderkit.renderer.gpu.pipeline import DEFAULT_MANIFEST, Pipeline
        from shaderkit.renderer.gpu.profiler import FrameProfiler
        from shaderkit.renderer.gpu.program_cache import ProgramCache

        self.ctx = ctx = moderngl.create_context(require=330)
        manifest = (os.path.join(self.options.shader_root, "programs.toml") if self.options.shader_root
                    else DEFAULT_MANIFEST)
        self.manifest_path = manifest
        self.cache = ProgramCache(ctx, manifest)
        self.pipeline = Pipeline(ctx, self.source, cache=self.cache)
        self.profiler = FrameProfiler(ctx)
        self.present = ctx.program(vertex_shader=_PRESENT_VS, fragment_shader=_PRESENT_FS)
        self.present_vao = ctx.vertex_array(self.present, [])
        self.frame_tex = None

    # -- input ---------------------------------------------------------------------------------
    def _touch(self) -> None:
        self.dirty = True

    def _quit(self, reason: str) -> None:
        if self._stop_reason is None:
            self._stop_reason = reason

    def _key_name(self, key: int):
        import glfw

        if glfw.KEY_A <= key <= glfw.KEY_Z:
            return chr(ord("A") + key - glfw.KEY_A)
        if glfw.KEY_0 <= key <= glfw.KEY_9:
            return str(key - glfw.KEY_0)
        if glfw.KEY_F1 <= key <= glfw.KEY_F12:
            return f"F{key - glfw.KEY_F1 + 1}"
        for name, attr in _GLFW_KEY.items():
            if key == getattr(glfw, f"KEY_{attr}"):
                return name
        return None

    def _glfw_key(self, window, key, scancode, action, mods):
        import glfw

        if action not in (glfw.PRESS, glfw.REPEAT):
            return
        name = self._key_name(key)
        if name is None:
            return
        held = tuple(m for m, bit in (("shift", glfw.MOD_SHIFT), ("ctrl", glfw.MOD_CONTROL),
                                      ("alt", glfw.MOD_ALT)) if mods & bit)
        self.key(name, held)

    def _window_to_pixels(self, x: float, y: float) -> tuple[float, float]:
        import glfw

        ww, wh = glfw.get_window_size(self.window)
        fw, fh = self.controller.viewport
        return x * fw / max(ww, 1), y * fh / max(wh, 1)

    def _glfw_button(self, window, button, action, mods):
        import glfw

        names = {glfw.MOUSE_BUTTON_LEFT: "left", glfw.MOUSE_BUTTON_RIGHT: "right",
                 glfw.MOUSE_BUTTON_MIDDLE: "middle"}
        if button not in names:
            return
        x, y = self._window_to_pixels(*glfw.get_cursor_pos(window))
        if action == glfw.PRESS:
            self.press(names[button], x, y)
        elif action == glfw.RELEASE:
            self.release()

    def _glfw_cursor(self, window, x, y):
        self.cursor(*self._window_to_pixels(x, y))

    def _glfw_scroll(self, window, dx, dy):
        self.scroll(dy, *self._cursor)

    def _pick(self, x: float, y: float):
        """The world point under pixel (x, y) of the last frame, or None (sky, nothing drawn)."""
        if self.pipeline.last_frame is None:
            return None
        w, h = self.pipeline.last_frame.camera.viewport
        xi, yi = int(min(max(x, 0), w - 1)), int(min(max(y, 0), h - 1))
        try:
            result = self.pipeline.pick(xi, yi)
        except ShaderkitError:
            return None
        return result.world if result.hit else None

    def press(self, button: str, x: float, y: float) -> None:
        self._cursor = (x, y)
        self._drag = (button, x, y, self._pick(x, y))

    def cursor(self, x: float, y: float) -> None:
        self._cursor = (x, y)
        if self._drag is None:
            return
        button, lx, ly, pivot = self._drag
        dx, dy = x - lx, y - ly
        if dx or dy:
            if button == "left":
                self.controller.orbit(pivot, dx, dy)
            else:
                self.controller.pan(pivot, dx, dy)
            self._touch()
        self._drag = (button, x, y, pivot)

    def release(self) -> None:
        self._drag = None

    def scroll(self, notches: float, x: float, y: float) -> None:
        self.controller.zoom(self._pick(x, y), notches)
        self._touch()

    def _centre_distance(self):
        w, h = self.controller.viewport
        point = self._pick(w / 2, h / 2)
        return None if point is None else float(np.linalg.norm(point - self.controller.position))

    def key(self, name: str, mods=()) -> None:
        """One key press (real or scripted)."""
        shift = "shift" in mods
        if self.panel.visible and name in ("Up", "Down", "Left", "Right"):
            if name in ("Up", "Down"):
                self.panel.move(-1 if name == "Up" else 1)
            else:
                self.panel.change(-1 if name == "Left" else 1)
            self._touch()
            return
        moves = {"W": (1, 0, 0), "Up": (1, 0, 0), "S": (-1, 0, 0), "Down": (-1, 0, 0),
                 "A": (0, -1, 0), "Left": (0, -1, 0), "D": (0, 1, 0), "Right": (0, 1, 0),
                 "PageUp": (0, 0, 1), "PageDown": (0, 0, -1)}
        if name in moves:
            f, r, u = moves[name]
            scale = 4.0 if shift else 1.0
            self.controller.move(f * scale, r * scale, u * scale, self._centre_distance())
        elif name == "Escape":
            self._quit("Escape")
        elif name == "Tab":
            self.panel.visible = not self.panel.visible
        elif name == "O":
            self.state.cycle_overlay(-1 if shift else 1)
            self._note(f"overlay {self.state.overlay_name} ({self.state.overlay})")
        elif name == "H":
            self.show_hud = not self.show_hud
        elif name == "F8":
            self.show_stats = not self.show_stats
            self.pipeline.profile = self.show_stats   # stages end in finish(): true per-stage times
        elif name == "F6":
            self.continuous = not self.continuous
            self._note("render loop: " + ("continuous" if self.continuous else "on demand"))
            self._event("loop", continuous=self.continuous)
        elif name == "F5":
            self._reload_all()
        elif name == "P":
            self._screenshot_next = self._screenshot_path()
        elif name == "U":
            self._print_url()
        elif name.isdigit():
            self._fly(int(name))
        else:
            return
        self._touch()

    def _fly(self, slot: int) -> None:
        if slot == 0:
            position, target = self.home
            label = "start"
        elif slot <= len(self.slots):
            label = self.slots[slot - 1]
            position, target = preset(label).world()
        else:
            self._note(f"no preset on key {slot} (presets here: {', '.join(self.slots)})")
            return
        self.controller.fly_to(position, target, self._anim_time)
        self._note(f"flying to {label}")

    # -- scripted input --------------------------------------------------------------------------
    def _play(self, event: ScriptEvent) -> None:
        w, h = self.controller.viewport
        x, y = event.at if event.at is not None else (w / 2, h / 2)
        if event.kind == "key":
            self.key(event.key, event.mods)
        elif event.kind == "drag":
            self.press(event.button, x, y)
            dx, dy = event.delta
            steps = max(1, math.ceil(max(abs(dx), abs(dy)) / 8.0))
            for i in range(1, steps + 1):
                self.cursor(x + dx * i / steps, y + dy * i / steps)
            self.release()
        elif event.kind == "scroll":
            self.scroll(event.delta[1], x, y)
        self._touch()

    # -- notes, report ---------------------------------------------------------------------------
    def _now(self) -> float:
        return time.perf_counter() - self._start

    def _note(self, text: str) -> None:
        self.messages.append((self._now() + MESSAGE_S, text))
        self.log(f"view: {text}")

    def _event(self, kind: str, **data) -> None:
        self.events.append({"t": round(self._now(), 5), "frame": self.frames, "kind": kind, **data})

    # -- shaders ---------------------------------------------------------------------------------
    def _reload_all(self) -> None:
        self.cache.reload_from_disk(None)
        self._reload_started = time.perf_counter()
        self._note("F5: reloading every shader from disk")

    def _frame_boundary(self) -> None:
        """Stage what changed on disk or on the server; swap it in before this frame."""
        if self.hot is not None:
            report = self.hot.frame_boundary()
            if report is not None:
                self._after_swap(report, time.perf_counter())
            return
        if self.watcher is not None:
            paths = self.watcher.take()
            if paths:
                self._reload_started = self.watcher.first_event
                self.cache.reload_from_disk(sorted(paths))
                self._event("files", paths=sorted(os.path.relpath(p, self.watcher.root) for p in paths),
                            first_event=round(self.watcher.first_event - self._start, 5))
        if self._reload_started is not None:
            report = self.cache.swap()
            self._after_swap(report, self._reload_started)
            self._reload_started = None

    def _after_swap(self, report, since: float) -> None:
        ms = (time.perf_counter() - since) * 1e3
        names = sorted({k.program for k in report.swapped})
        if not report.failed:
            self._variant_error = None
        if report.failed:
            self._note(f"shader error: {len(report.failed)} program(s) keep their last good version")
        elif names:
            self._note(f"reloaded {', '.join(names)} ({report.compiled} compiled, {ms:.0f} ms)")
        else:
            self._note("shaders unchanged: nothing to swap")
        self._event("reload", swapped=[str(k) for k in report.swapped],
                    failed={str(k): text for k, text in report.failed.items()},
                    compiled=report.compiled, ms=round(ms, 2))
        self._touch()

    def shader_errors(self) -> list[str]:
        errors = list(dict.fromkeys(self.cache.errors.values()))
        if self._variant_error:
            errors.append(self._variant_error)
        if self.hot is not None and self.hot.client.current is not None:
            for e in self.hot.client.current.errors:
                errors.append(f"server: {e.get('location') or ''}: {e.get('message')}")
        return errors

    # -- the frame -------------------------------------------------------------------------------
    def _sun_at(self, when):
        from shaderkit.renderer.scene.sun import sun_position

        lat, lon, _ = (float(v) for v in self.controller.camera.lat_lon_alt())
        key = (when, round(lat, 2), round(lon, 2))
        hit = self._sun_cache.get(key)
        if hit is None:
            if len(self._sun_cache) > 256:
                self._sun_cache.clear()
            algorithm = getattr(self.request, "sun_algorithm", "suncalc")
            hit = self._sun_cache[key] = tuple(
                float(v) for v in sun_position(when, lat, lon, algorithm=algorithm).sun_light_dir())
        return hit

    def settings(self) -> RenderSettings:
        return self.state.settings(self.base, self._sun_at)

    def _will_compile(self, settings: RenderSettings) -> bool:
        axes = (tuple(sorted(settings.axis_values().items())), settings.ssao, settings.ssao_half_res,
                settings.csm and not settings.raymarch_shadows)
        new = axes not in self._seen_axes
        self._seen_axes.add(axes)
        return new and self.frames > 0

    def _draw(self) -> None:
        import moderngl

        from shaderkit.renderer.gpu.program_cache import ProgramBuildError

        fw, fh = self._framebuffer_size()
        if (fw, fh) != self.controller.viewport:
            self.controller.set_viewport((fw, fh))
        settings = self.settings()
        if self._will_compile(settings) and self.frame_tex is not None:
            self._present(extra=["compiling ..."])   # the old picture while the driver works
        camera = self.controller.camera
        start = time.perf_counter()
        try:
            frame = self.pipeline.render(camera, settings)
        except ProgramBuildError as err:   # a variant whose first build fails: nothing to keep
            self._note(f"cannot build {err.key}; back to the previous settings")
            self._event("build_error", text=err.text)
            self._variant_error = err.text
            if self._good_state is not None and self._good_state != self.state:
                self._restore(self._good_state)
            else:
                self.dirty = False
            return
        self._good_state = dataclasses.replace(self.state)
        ms = (time.perf_counter() - start) * 1e3
        self.frame_ms.append(ms)
        self.profiler.end_frame(frame.stats, ms)
        s = frame.stats
        if s.compiles:
            self._note(f"compiled {s.compiles} program(s): driver link {s.driver_link_ms:.0f} ms, "
                       f"first draw {s.driver_first_draw_ms:.0f} ms")
            self._event("compile", programs=s.compiles, link_ms=round(s.driver_link_ms, 2),
                        first_draw_ms=round(s.driver_first_draw_ms, 2))
        image = frame.image
        h, w = image.shape[:2]
        if self.frame_tex is None or self.frame_tex.size != (w, h):
            if self.frame_tex is not None:
                self.frame_tex.release()
            self.frame_tex = self.ctx.texture((w, h), 3, alignment=1)
            self.frame_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.frame_tex.write(np.ascontiguousarray(image).tobytes(), alignment=1)
        self._present()
        self.frames += 1
        self.frame_times.append(self._now())
        self.frame_cameras.append(camera.position.tolist())
        self.dirty = False

    def _framebuffer_size(self):
        import glfw

        fw, fh = glfw.get_framebuffer_size(self.window)
        return (max(int(fw), 1), max(int(fh), 1))

    def _overlay_blocks(self, extra=()) -> list[Block]:
        blocks = []
        if self.show_hud:
            recent = list(self.frame_ms)
            ms = sum(recent) / len(recent) if recent else 0.0
            s = self.state
            effects = " ".join(f"{label} {name}" for label, name in
                               (("ao", s.ssao), ("shadows", s.shadows), ("lines", s.height_lines)) if name)
            lines = [f"{ms:.0f} ms  {'continuous' if self.continuous else 'on demand'}  {s.overlay_name}"
                     + (f"  {effects}" if effects else ""),
                     ("" if s.day is None else f"{s.day.isoformat()} {s.minutes // 60:02d}:{s.minutes % 60:02d}  ")
                     + f"q {s.quality:g}  Tab panel  F8 stats"]
            now = self._now()
            lines += [text for until, text in self.messages if until > now]
            lines += list(extra)
            blocks.append(Block(tuple(lines)))
        elif extra:
            blocks.append(Block(tuple(extra)))
        if self.show_stats:
            summary = self.profiler.summary()
            lines = [f"timers (ms)  {summary['frames']} frames", f"{'':<12}{'last':>8}{'avg':>8}{'max':>8}"]
            for name, t in summary["timers"].items():
                if t["frames"]:
                    lines.append(f"{name:<12}{t['last']:>8.1f}{t['average']:>8.1f}{t['max']:>8.1f}")
            st = self.cache.stats
            lat, lon, alt = (float(v) for v in self.controller.camera.lat_lon_alt())
            lines.append(f"lat {lat:.4f} lon {lon:.4f} alt {alt:.0f} m")
            lines.append(f"programs {st.compiles} linked, {st.swaps} swapped, link {st.link_seconds * 1e3:.0f} ms")
            blocks.append(Block(tuple(lines), "bottom_right"))
        if self.panel.visible:
            blocks.append(Block(tuple(self.panel.lines()), "left", highlight=self.panel.row + 1))
        errors = self.shader_errors()
        if errors:
            lines = ["shader error (the last good program keeps drawing; fix and save):"]
            for text in errors[:3]:
                lines += text.rstrip().splitlines()[:12]
            blocks.append(Block(tuple(lines), "bottom", ERROR_FG, ERROR_BG))
        return blocks

    def _overlay_texture(self, size, extra=()):
        """The text overlay as a texture, drawn again only when its text changed."""
        now = self._now()
        if extra or now - self._hud_time >= HUD_REFRESH_S or self._overlay_key is None \
                or self._overlay_key[0] != size or self._overlay_key[2] or self.dirty:
            blocks = self._overlay_blocks(extra)
            key = (size, tuple(blocks), bool(extra))
            self._hud_time = now
            if key != self._overlay_key:
                self._overlay_key = key
                if self._overlay_tex is not None:
                    self._overlay_tex.release()
                    self._overlay_tex = None
                if blocks:
                    rgba = render_overlay(size, blocks)
                    self._overlay_tex = self.ctx.texture(size, 4, np.ascontiguousarray(rgba).tobytes())
        return self._overlay_tex

    def _present(self, extra=()) -> None:
        import glfw
        import moderngl

        ctx = self.ctx
        fw, fh = self._framebuffer_size()
        ctx.screen.use()
        ctx.viewport = (0, 0, fw, fh)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.frame_tex.use(0)
        self.present["image"].value = 0
        self.present_vao.render(moderngl.TRIANGLES, vertices=3)
        overlay = self._overlay_texture((fw, fh), extra)
        if overlay is not None:
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
            overlay.use(0)
            self.present_vao.render(moderngl.TRIANGLES, vertices=3)
            ctx.disable(moderngl.BLEND)
        if self._screenshot_next and not extra:
            self._save_screen(self._screenshot_next)
            self._screenshot_next = None
        glfw.swap_buffers(self.window)

    def _read_screen(self) -> np.ndarray:
        fw, fh = self._framebuffer_size()
        data = self.ctx.screen.read(viewport=(0, 0, fw, fh), components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(fh, fw, 3)[::-1]

    def _save_screen(self, path: str) -> None:
        from shaderkit.renderer.contact_sheet import save_png

        try:
            save_png(self._read_screen(), path)
        except OSError as err:
            raise ShaderkitError(f"cannot write {path}: {err.strerror or err}") from None
        self._note(f"screenshot {path}")

    def _screenshot_path(self) -> str:
        n = 1
        while True:
            path = os.path.join(self.options.screenshot_dir, f"view-{n:03d}.png")
            if not os.path.exists(path):
                return path
            n += 1

    # -- the URL ---------------------------------------------------------------------------------
    def url_state(self):
        from datetime import datetime

        from shaderkit.renderer.scene.urlstate import GeoPoint, UrlState, canonical_config, default_config
        from shaderkit.renderer.terrain.geo import world_to_lat_lon_alt

        camera = self.controller.camera
        settings = self.settings()
        values = default_config()
        values.update(settings.shared_config())
        config = canonical_config(values)
        eye = GeoPoint(*(float(v) for v in world_to_lat_lon_alt(camera.position)))
        look = GeoPoint(*(float(v) for v in world_to_lat_lon_alt(camera.look_at_point())))
        when = self.state.when()
        naive = None if when is None else datetime(when.year, when.month, when.day, when.hour, when.minute)
        return UrlState(config=config, campos=eye, lookat=look, date=naive, quality=settings.quality)

    def _print_url(self) -> None:
        from shaderkit.renderer.scene.urlstate import encode_query

        query = encode_query(self.url_state())
        print(query, flush=True)
        tz = "" if self.state.day is None else f" --tz {self.zone}"
        self._note("URL state printed on stdout")
        self.log(f"view: python cli.py render --url '{query}'{tz}"
                 + ("" if not self.request.dem else f" --dem {self.request.dem}"))

    # -- the loop --------------------------------------------------------------------------------
    def _wait(self) -> None:
        import glfw

        busy = (self.continuous or self.dirty or self.controller.flying or self._drag is not None
                or self._reload_started is not None)
        if busy:
            glfw.poll_events()
            return
        timeout = IDLE_WAIT_S
        if self.watcher is not None and self.watcher.pending:
            timeout = self.watcher.debounce_s
        nxt = self.script.next_time
        if nxt is not None:
            timeout = min(timeout, max(nxt - self._now(), 0.0))
        if self.options.quit_after is not None:
            timeout = min(timeout, max(self.options.quit_after - self._now(), 0.0))
        if self.show_hud:   # a note leaving the HUD is a change to draw
            soonest = min((until for until, _ in self.messages), default=None)
            if soonest is not None:
                timeout = min(timeout, max(soonest - self._now(), 0.0) + 0.01)
        glfw.wait_events_timeout(max(timeout, 0.001))

    def _step(self) -> None:
        for event in self.script.due(self.frames, self._now()):
            self._play(event)
        if self._stop_reason is not None:
            return
        self._frame_boundary()
        if self.scripted:
            if self.continuous or self.dirty or self.controller.flying:
                self._anim_time += SCRIPT_DT
        else:
            self._anim_time = self._now()
        if self.controller.update(self._anim_time):
            self._touch()
        if any(until <= self._now() for until, _ in self.messages):
            self.messages = deque(((u, t) for u, t in self.messages if u > self._now()), maxlen=4)
            if self.show_hud:
                self._touch()
        if self.continuous or self.dirty:
            self._draw()

    def run(self) -> int:
        import glfw

        def on_term(*_):
            self._quit("SIGTERM")
            with contextlib.suppress(glfw.GLFWError):   # not initialised yet: no loop to wake
                glfw.post_empty_event()

        def on_usr1(*_):
            self._screenshot_next = self._screenshot_path()
            self._touch()
            with contextlib.suppress(glfw.GLFWError):
                glfw.post_empty_event()

        previous = signal.signal(signal.SIGTERM, on_term)
        previous_usr1 = signal.signal(signal.SIGUSR1, on_usr1)
        self.watcher = self.hot = None
        try:
            self._open_window()
            self._open_gl()
            self._start = time.perf_counter()
            self._start_reload()
            self.log(f"view: {self.source.name}, preset {self.preset_name}, "
                     f"{self.options.size[0]}x{self.options.size[1]}, on {self.ctx.info['GL_RENDERER']}; "
                     f"presets on 1..{len(self.slots)}: {', '.join(self.slots)}")
            self.log("view: ready")
            while self._stop_reason is None:
                self._wait()
                if self._stop_reason is not None:
                    break
                self._step()
                if self.options.frames is not None and self.frames >= self.options.frames:
                    self._quit(f"{self.frames} frames")
                if self.options.quit_after is not None and self._now() >= self.options.quit_after:
                    self._quit(f"--quit-after {self.options.quit_after:g} s")
                if glfw.window_should_close(self.window):
                    self._quit("window closed")
            if self.options.screenshot and self.frame_tex is not None:
                self._screenshot_next = None
                self._present_for_screenshot(self.options.screenshot)
            self.log(f"view: quit ({self._stop_reason}) after {self.frames} frames")
            return 0
        finally:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGUSR1, previous_usr1)
            self._close()

    def _present_for_screenshot(self, path: str) -> None:
        """The last frame (as shown, text included) drawn once more and saved."""
        self._screenshot_next = path
        self._present()

    def _start_reload(self) -> None:
        import glfw

        if self.options.watch_url:
            from shaderkit.renderer.reload.apply import HotReload
            from shaderkit.renderer.reload.client import ReloadClient

            client = ReloadClient(self.options.watch_url, targets=(self.cache.target,),
                                  name="view --watch").start()
            self.hot = HotReload(client, self.cache)
            self.log(f"view: following {self.options.watch_url}")
        elif self.options.watch_files:
            from .watch import ShaderWatcher

            root = os.path.dirname(os.path.abspath(self.manifest_path))
            self.watcher = ShaderWatcher(root, glfw.post_empty_event).start()
            self.log(f"view: watching {root}")

    def write_report(self) -> None:
        if not self.options.report:
            return
        doc = {"frames": self.frames, "frame_times": [round(t, 5) for t in self.frame_times],
               "clock_start": self._start,   # time.perf_counter() (CLOCK_MONOTONIC) at t = 0
               "frame_ms": list(self.frame_ms),
               "frame_cameras": self.frame_cameras, "events": self.events, "quit": self._stop_reason,
               "continuous": self.continuous, "errors": self.shader_errors() if hasattr(self, "cache") else [],
               "camera": {"position": self.controller.position.tolist(),
                          "target": self.controller.target.tolist()},
               "overlay": self.state.overlay, "presets": self.slots}
        try:
            with open(self.options.report, "w", encoding="utf-8") as fh:
                json.dump(doc, fh, indent=1)
        except OSError as err:
            raise ShaderkitError(f"cannot write {self.options.report}: {err.strerror or err}") from None

    def _close(self) -> None:
        import glfw

        try:
            self.write_report()
        finally:
            if self.hot is not None:
                self.hot.client.stop()
            if self.watcher is not None:
                self.watcher.stop()
            if getattr(self, "pipeline", None) is not None:
                from shaderkit.renderer.gpu.gl_context import park_framebuffer
                park_framebuffer(self.ctx)
                if self.frame_tex is not None:
                    self.frame_tex.release()
                if self._overlay_tex is not None:
                    self._overlay_tex.release()
                self.present_vao.release()
                self.present.release()
                self.pipeline.release()
                self.cache.release()
                self.profiler.release()
            if self.window is not None:
                glfw.destroy_window(self.window)
                self.window = None
            glfw.terminate()


def view(settings: RenderSettings, request: SceneRequest, options: ViewerOptions, *,
         log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> int:
    """Open the viewer and run it until Esc, SIGTERM, --frames or --quit-after; 0 when it closed
    cleanly.  ``options.screenshot``: the last frame as shown, as PNG."""
    if options.frames is not None and not 1 <= options.frames <= 1_000_000:
        raise UsageError("--frames must be 1..1000000")
    if options.quit_after is not None and not options.quit_after > 0:
        raise UsageError("--quit-after must be > 0 seconds")
    return Viewer(settings, request, options, log=log).run()
