"""The parameter panel (Tab) as an imgui window (imgui-bundle), drawn by ``imgui_gl``.

It edits the same ``ViewState`` the hotkeys and the keyboard rows (``state.Panel``: Up/Down,
Left/Right) edit, so a variant compiles on first use and switching back compiles nothing,
whichever way the change came.  The row the keys would change is highlighted.

Input: the window hands every mouse / key event to ``PanelUI`` while the panel is shown; a
press over one of imgui's windows (the panel, an open combo list) or while a combo list is
open belongs to imgui, and so do its drag and release: the camera does not move.  imgui reads
queued input one button change per frame (its trickle queue), so ``pending`` counts the frames
still wanted after input; a scripted click runs those frames at once (``settle``).
Coordinates are framebuffer pixels (the script's and the screenshot's); on a HiDPI screen
the panel is drawn at 1 pixel per imgui unit.
"""

from __future__ import annotations

import calendar
import dataclasses
from datetime import date, timedelta

from imgui_bundle import imgui

from shaderkit.renderer.scene.settings import OVERLAY_NAMES

from .imgui_gl import ImguiRenderer
from .state import GROUPS, QUALITIES, ROWS, Panel, ViewState

MARGIN = 8
PANEL_WIDTH = 300
BUTTONS = {"left": 0, "right": 1, "middle": 2}
FRAMES_AFTER_INPUT = 3       # a press, its release, and one to show the result
_ROW_COLOUR = imgui.ImVec4(0.55, 0.42, 0.08, 1.0)   # the keyboard rows' selection
_GROUP_LABELS = {"ssao": "AO", "shadows": "shadows", "height_lines": "height lines"}
_KEYS = {**{c: getattr(imgui.Key, c.lower()) for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ"},
         **{str(d): getattr(imgui.Key, f"_{d}") for d in range(10)},
         **{f"F{n}": getattr(imgui.Key, f"f{n}") for n in range(1, 13)},
         "Escape": imgui.Key.escape, "Tab": imgui.Key.tab, "Space": imgui.Key.space,
         "Enter": imgui.Key.enter, "Left": imgui.Key.left_arrow, "Right": imgui.Key.right_arrow,
         "Up": imgui.Key.up_arrow, "Down": imgui.Key.down_arrow, "PageUp": imgui.Key.page_up,
         "PageDown": imgui.Key.page_down, "Home": imgui.Key.home, "End": imgui.Key.end,
         "Backspace": imgui.Key.backspace, "Minus": imgui.Key.minus, "Equal": imgui.Key.equal}
_MODS = (("shift", imgui.Key.mod_shift), ("ctrl", imgui.Key.mod_ctrl), ("alt", imgui.Key.mod_alt))


def _printf_safe(text: str) -> str:
    return text.replace("%", "%%")   # slider formats are printf formats


class PanelUI:
    """One imgui context and its renderer on the viewer's GL context."""

    def __init__(self, ctx, state: ViewState, panel: Panel):
        self.state, self.panel = state, panel
        self.context = imgui.create_context()
        imgui.set_current_context(self.context)
        self.io = imgui.get_io()
        self.io.set_ini_filename(None)        # no imgui.ini left in the working folder
        self.io.config_flags |= imgui.ConfigFlags_.no_mouse_cursor_change
        self.renderer = ImguiRenderer(ctx)
        self.rects: dict[str, tuple] = {}     # widget -> (x, y, w, h), the last frame's layout
        self.windows: list[tuple] = []        # imgui windows drawn last frame (panel, open list)
        self.pending = 0                      # frames still wanted for queued input
        self.captured: str | None = None      # the button of a press that began on imgui: its drag is imgui's
        self.frames = 0

    # -- input -----------------------------------------------------------------------------------
    def wants_mouse(self, x: float, y: float) -> bool:
        if not self.panel.visible:
            return False
        popup_open = len(self.windows) > 1    # a click outside closes it, as imgui does
        return popup_open or any(wx <= x < wx + ww and wy <= y < wy + wh for wx, wy, ww, wh in self.windows)

    @property
    def wants_keyboard(self) -> bool:
        return self.panel.visible and self.io.want_capture_keyboard   # a text field being edited

    def _queued(self) -> None:
        self.pending = FRAMES_AFTER_INPUT

    def mouse_pos(self, x: float, y: float) -> None:
        self.io.add_mouse_pos_event(float(x), float(y))
        self._queued()

    def mouse_button(self, button: str, down: bool) -> None:
        self.io.add_mouse_button_event(BUTTONS[button], down)
        self._queued()

    def wheel(self, notches: float) -> None:
        self.io.add_mouse_wheel_event(0.0, float(notches))
        self._queued()

    def modifiers(self, mods) -> None:
        for mod, key in _MODS:
            self.io.add_key_event(key, mod in mods)

    def key(self, name: str, down: bool, mods=()) -> None:
        self.modifiers(mods)
        if name in _KEYS:
            self.io.add_key_event(_KEYS[name], down)
        self._queued()

    def char(self, codepoint: int) -> None:
        self.io.add_input_character(codepoint)
        self._queued()

    # -- frames ----------------------------------------------------------------------------------
    def frame(self, size: tuple[int, int], status, dt: float) -> bool:
        """One imgui frame: queued input applied to the state, the panel laid out; True when the
        state changed (the caller draws the terrain again)."""
        imgui.set_current_context(self.context)
        self.io.display_size = imgui.ImVec2(*size)
        self.io.delta_time = max(dt, 1e-4)
        before = dataclasses.replace(self.state)
        imgui.new_frame()
        self._build(size, status)
        imgui.render()
        self.renderer.update_textures()
        self.pending = max(self.pending - 1, 0)
        self.frames += 1
        return self.state != before

    def draw(self, size: tuple[int, int]) -> None:
        """The last frame's panel over the bound framebuffer."""
        imgui.set_current_context(self.context)
        self.renderer.render(imgui.get_draw_data(), size)

    def release(self) -> None:
        imgui.set_current_context(self.context)
        self.renderer.release()
        imgui.destroy_context(self.context)

    # -- the panel -------------------------------------------------------------------------------
    def _window_rect(self) -> tuple:
        (x, y), (w, h) = imgui.get_window_pos(), imgui.get_window_size()
        return (x, y, w, h)

    def _mark(self, key: str, width: float | None = None) -> None:
        """The frame of the widget that comes next (its clickable box, the label excluded)."""
        x, y = imgui.get_cursor_screen_pos()
        self.rects[key] = (x, y, imgui.calc_item_width() if width is None else width, imgui.get_frame_height())

    def _row(self, name: str) -> bool:
        """Highlight the next widget when the keyboard rows point at ``name``; pop afterwards."""
        selected = ROWS[self.panel.row].name == name
        if selected:
            imgui.push_style_color(imgui.Col_.frame_bg, _ROW_COLOUR)
        return selected

    def _end_row(self, selected: bool) -> None:
        if selected:
            imgui.pop_style_color()

    def _combo(self, key: str, label: str, choices, current, name):
        chosen = current
        selected = self._row(key)
        self._mark(key)
        if imgui.begin_combo(label, name(current)):
            self.windows.append(self._window_rect())
            for choice in choices:
                clicked, _ = imgui.selectable(name(choice), choice == current)
                (x0, y0), (x1, y1) = imgui.get_item_rect_min(), imgui.get_item_rect_max()
                self.rects[f"{key}:{name(choice)}"] = (x0, y0, x1 - x0, y1 - y0)
                if clicked:
                    chosen = choice
            imgui.end_combo()
        self._end_row(selected)
        return chosen

    def _build(self, size, status) -> None:
        s = self.state
        self.rects, self.windows = {}, []
        imgui.set_next_window_pos(imgui.ImVec2(size[0] - MARGIN, MARGIN), imgui.Cond_.first_use_ever,
                                  imgui.ImVec2(1.0, 0.0))
        # a fixed width, the height fitted: the widgets stay put while the notes change
        imgui.set_next_window_size(imgui.ImVec2(PANEL_WIDTH, 0.0), imgui.Cond_.always)
        flags = (imgui.WindowFlags_.no_saved_settings | imgui.WindowFlags_.no_collapse
                 | imgui.WindowFlags_.no_focus_on_appearing)
        imgui.begin("parameters (Tab)###parameters", None, flags)
        self.windows.append(self._window_rect())
        imgui.push_item_width(170)

        selected = s.day is None and ROWS[self.panel.row].name in ("time", "day")   # keys turn it on
        if selected:
            imgui.push_style_color(imgui.Col_.frame_bg, _ROW_COLOUR)
        self._mark("sun", imgui.get_frame_height())
        changed, on = imgui.checkbox("sun at a date and time", s.day is not None)
        self._end_row(selected)
        if changed:
            s.day = None if not on else s.day or date(2024, 6, 21)
        if s.day is not None:
            selected = self._row("time")
            self._mark("time")
            label = f"{s.minutes // 60:02d}:{s.minutes % 60:02d} {s.zone}"
            changed, minutes = imgui.slider_int("time of day", s.minutes, 0, 24 * 60 - 1, _printf_safe(label))
            self._end_row(selected)
            if changed:
                s.minutes = minutes
            selected = self._row("day")
            self._mark("day")
            year = s.day.year
            days = 366 if calendar.isleap(year) else 365
            changed, day = imgui.slider_int("date", s.day.timetuple().tm_yday, 1, days, s.day.isoformat())
            self._end_row(selected)
            if changed:
                s.day = date(year, 1, 1) + timedelta(days=day - 1)
        else:
            imgui.text_disabled("the light as given (--url / the defaults)")

        imgui.separator()
        for group in GROUPS:
            value = self._combo(group, _GROUP_LABELS[group], (None,) + self.panel.choices.sets(group), getattr(s, group),
                                lambda n: n or "off")
            setattr(s, group, value)
        s.quality = self._combo("quality", "quality", sorted(set(QUALITIES) | {s.quality}), s.quality,
                                lambda q: f"{q:g}")
        s.overlay = self._combo("overlay", "overlay", self.panel.choices.overlays, s.overlay,
                                lambda o: OVERLAY_NAMES.get(o, str(o)))
        imgui.pop_item_width()

        imgui.separator()
        for line in status:
            if line.startswith("compiling"):
                imgui.text_colored(imgui.ImVec4(1.0, 0.8, 0.2, 1.0), line)
            else:
                imgui.text_wrapped(line)
        imgui.text_disabled("keys: Up/Down row, Left/Right value")
        imgui.end()
