"""The desktop viewer: a glfw window running the deferred pipeline of ``render`` (``cli.py view``).

::

    glfw window (GL 3.3 core, EGL where the driver offers it) -> moderngl context on it
    loop:  inputs (glfw callbacks, or --script events through the same handlers)
           -> frame boundary: shader edits (watched files or a served bundle) staged and swapped
           -> camera flight step -> if continuous, or anything changed: Pipeline.render
           -> the frame as a texture on the window, the text overlay and the imgui panel
              blended over it -> swap

Hotkeys: mouse left drag orbits about the picked point, right drag pans, wheel zooms towards
the cursor; WASD / arrows move, PageUp / PageDown rise and sink; 1..9 fly to the presets in
the data, 0 back to the start; O / Shift+O cycle the overlays; Tab the parameter panel (an
imgui window: click and drag its widgets, or its keys Up/Down, Left/Right); F5 reloads every shader from disk; F6 continuous / on demand;
F8 statistics; H the HUD; P a screenshot; U prints the URL state (``render --url``); Esc quits.
SIGTERM (and closing the window) quit cleanly too; SIGUSR1 saves a screenshot as P does (for automation).

The ``Viewer`` is the view's state (set up here) with one mixin per job: ``window`` (the glfw
window and GL objects), ``inputs`` (mouse, hotkeys, scripted events), ``reloading`` (shader
edits), ``manifest_live`` (programs.toml edits), ``frame`` (drawing and presenting), ``exports`` (screenshots, URL state, report) and
``loop`` (the loop, signals, shut-down).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from shaderkit.errors import UsageError
from shaderkit.renderer.render import DEFAULT_ZONE, PRESET_ZONES, SceneRequest, build_scene
from shaderkit.renderer.scene.presets import preset, preset_names
from shaderkit.renderer.scene.settings import RenderSettings

from .controls import CameraController
from .exports import ExportMixin
from .frame import FrameMixin
from .inputs import InputMixin
from .loop import LoopMixin
from .manifest_live import ManifestMixin
from .reloading import ReloadMixin
from .script import ScriptPlayer
from .state import Panel, ViewState
from .window import KEY_NAMES, WindowMixin

LOG = logging.getLogger("shaderkit.renderer.viewer")
MESSAGE_S = 4.0          # how long a note (screenshot saved, reloaded, compiled) stays in the HUD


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


class Viewer(WindowMixin, InputMixin, ReloadMixin, ManifestMixin, FrameMixin, ExportMixin, LoopMixin):
    """The view's state: scene, camera controller, panel, presets, loop flags and the notes."""

    def __init__(self, settings: RenderSettings, request: SceneRequest, options: ViewerOptions,
                 log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)):
        self.options = options
        self.log = log
        self.request = SceneRequest(**{**request.__dict__, "size": options.size})
        self.source, self.preset_name, camera, settings = build_scene(settings, self.request, log=log)
        self.zone = self.request.tz or PRESET_ZONES.get(self.preset_name, DEFAULT_ZONE)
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
        # programs.toml: its sets and defaults shape the base settings and the panel's lists
        from shaderkit.resources import bundled_manifest

        root = options.shader_root
        self._load_start_manifest(os.path.join(root, "programs.toml") if root else str(bundled_manifest()),
                                  settings)
        self.panel = Panel(self.state, self.choices)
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
        self.frame_pending: list[int] = []          # tiles each frame drew without (still loading)
        self._arrivals_seen = 0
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
        self._manifest_recheck = False               # F5: programs.toml too, at the next boundary
        self.window = None
        self._good_state = None
        self._variant_error: str | None = None
        self.ui = None                               # panel_ui.PanelUI, made with the GL context
        self._ui_changed = False                     # the panel changed the state since the last step
        self._ui_time = 0.0
        self._last_compile: str | None = None        # the panel's note on the last variant compiled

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

    # -- notes, report ---------------------------------------------------------------------------
    def _now(self) -> float:
        return time.perf_counter() - self._start

    def _note(self, text: str) -> None:
        self.messages.append((self._now() + MESSAGE_S, text))
        self.log(f"view: {text}")

    def _event(self, kind: str, **data) -> None:
        self.events.append({"t": round(self._now(), 5), "frame": self.frames, "kind": kind, **data})


def view(settings: RenderSettings, request: SceneRequest, options: ViewerOptions, *,
         log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> int:
    """Open the viewer and run it until Esc, SIGTERM, --frames or --quit-after; 0 when it closed
    cleanly.  ``options.screenshot``: the last frame as shown, as PNG."""
    if options.frames is not None and not 1 <= options.frames <= 1_000_000:
        raise UsageError("--frames must be 1..1000000")
    if options.quit_after is not None and not options.quit_after > 0:
        raise UsageError("--quit-after must be > 0 seconds")
    return Viewer(settings, request, options, log=log).run()


__all__ = ["KEY_NAMES", "Viewer", "ViewerOptions", "view"]
