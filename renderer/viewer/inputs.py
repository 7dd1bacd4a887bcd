"""The viewer's input dispatch: mouse gestures (orbit about the picked point, pan, zoom to the
cursor), the hotkeys, preset flights and ``--script`` events played through the same handlers.
While the panel is shown, the mouse over it (and a drag that began there) is imgui's
(``panel_ui``), never the camera's.
"""

from __future__ import annotations

import math

import numpy as np

from shaderkit.errors import ShaderkitError
from shaderkit.renderer.scene.presets import preset

from .script import ScriptEvent


class InputMixin:
    """One press / drag / scroll / key (real or scripted) -> the camera controller, the panel and
    the viewer's toggles; marks the view dirty."""

    def _touch(self) -> None:
        self.dirty = True

    def _quit(self, reason: str) -> None:
        if self._stop_reason is None:
            self._stop_reason = reason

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
        if self.ui.wants_mouse(x, y):   # on the panel: imgui's, the camera stays
            self.ui.mouse_pos(x, y)
            self.ui.mouse_button(button, True)
            self.ui.captured = button
            self._drag = None
            return
        self._drag = (button, x, y, self._pick(x, y))

    def cursor(self, x: float, y: float) -> None:
        self._cursor = (x, y)
        if self.panel.visible:   # hover, and the drag of a slider
            self.ui.mouse_pos(x, y)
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

    def release(self, button: str = "left") -> None:
        if self.ui.captured:
            self.ui.mouse_button(self.ui.captured, False)
            self.ui.captured = None
        if self._drag is not None and self._drag[0] == button:   # another button ends no drag
            self._drag = None

    def scroll(self, notches: float, x: float, y: float) -> None:
        if self.ui.wants_mouse(x, y):
            self.ui.mouse_pos(x, y)
            self.ui.wheel(notches)
            return
        self.controller.zoom(self._pick(x, y), notches)
        self._touch()

    def _centre_distance(self):
        w, h = self.controller.viewport
        point = self._pick(w / 2, h / 2)
        return None if point is None else float(np.linalg.norm(point - self.controller.position))

    def key(self, name: str, mods=()) -> None:
        """One key press (real or scripted)."""
        shift = "shift" in mods
        if name == "Tab" and self.ui.captured:   # a drag on the panel, cut short by hiding it
            self.release()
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
            self.state.cycle_overlay(-1 if shift else 1, self.choices.overlays)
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

    def _play(self, event: ScriptEvent) -> None:
        """A scripted event; on the panel, imgui gets a frame after each step (as a real mouse
        gives it: imgui reads one button change per frame)."""
        w, h = self.controller.viewport
        x, y = event.at if event.at is not None else (w / 2, h / 2)
        if event.kind == "key":
            self.key(event.key, event.mods)
        elif event.kind in ("drag", "click"):
            self.cursor(x, y)
            self._settle_ui()
            self.press(event.button, x, y)
            self._settle_ui()
            dx, dy = event.delta
            steps = max(1, math.ceil(max(abs(dx), abs(dy)) / 8.0)) if dx or dy else 0
            for i in range(1, steps + 1):
                self.cursor(x + dx * i / steps, y + dy * i / steps)
                self._settle_ui()
            self.release(event.button)
            self._settle_ui()
        elif event.kind == "scroll":
            self.scroll(event.delta[1], x, y)
            self._settle_ui()
        self._touch()
