"""The viewer's window and the GL objects on it: the glfw window (GL 3.3 core, EGL where the
driver offers it), the moderngl context, pipeline and program cache on it, the present program,
the imgui panel (``panel_ui``), and glfw's key / mouse / character callbacks translated into
the viewer's own input calls (``inputs.py``).
"""

from __future__ import annotations

import os

from shaderkit.errors import ShaderkitError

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


def _wake() -> None:
    """From a tile loader's thread: wake glfw_wait_events (on demand sleeps there)."""
    import glfw

    try:
        glfw.post_empty_event()
    except Exception:   # noqa: BLE001, S110 - glfw terminated (shutting down): nothing to wake
        pass


def _held(mods: int) -> tuple:
    import glfw

    return tuple(m for m, bit in (("shift", glfw.MOD_SHIFT), ("ctrl", glfw.MOD_CONTROL), ("alt", glfw.MOD_ALT))
                 if mods & bit)


class WindowMixin:
    """Opens the window and the GL objects; the callbacks call ``key`` / ``press`` / ``cursor`` /
    ``release`` / ``scroll`` / ``_touch`` / ``_quit`` of ``inputs.InputMixin``."""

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
        glfw.set_char_callback(window, self._glfw_char)
        glfw.set_framebuffer_size_callback(window, lambda *_: self._touch())
        glfw.set_window_refresh_callback(window, lambda *_: self._touch())
        glfw.set_window_close_callback(window, lambda *_: self._quit("window closed"))
        return window

    def _open_gl(self):
        import moderngl

        from shaderkit.renderer.gpu.pipeline import Pipeline
        from shaderkit.renderer.gpu.profiler import FrameProfiler
        from shaderkit.renderer.gpu.program_cache import ProgramCache

        self.ctx = ctx = moderngl.create_context(require=330)
        self.cache = ProgramCache(ctx, self.manifest)   # loaded at start-up (manifest_live)
        # tiles stream in on worker threads; each arrival wakes the loop (an arrival is a change)
        self.pipeline = Pipeline(ctx, self.source, cache=self.cache, streaming=True)
        self.pipeline.loader.on_arrival = _wake
        self._arrivals_seen = 0
        self.profiler = FrameProfiler(ctx)
        self.present = ctx.program(vertex_shader=_PRESENT_VS, fragment_shader=_PRESENT_FS)
        self.present_vao = ctx.vertex_array(self.present, [])
        self.frame_tex = None
        # importing imgui_bundle points PYGLFW_LIBRARY at its own libglfw: ours is loaded already,
        # and child processes keep it too
        saved = os.environ.get("PYGLFW_LIBRARY")
        from .panel_ui import PanelUI

        if saved is None:
            os.environ.pop("PYGLFW_LIBRARY", None)
        else:
            os.environ["PYGLFW_LIBRARY"] = saved

        self.ui = PanelUI(ctx, self.state, self.panel)   # its lists: panel.choices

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

        name = self._key_name(key)
        if name is None:
            return
        held = _held(mods)
        if self.panel.visible and name != "Tab":   # imgui sees presses and releases (ctrl+click on
            self.ui.key(name, action != glfw.RELEASE, held)   # a slider types a value); Tab is ours
        if action not in (glfw.PRESS, glfw.REPEAT) or self.ui.wants_keyboard:
            return
        self.key(name, held)

    def _glfw_char(self, window, codepoint):
        if self.panel.visible:
            self.ui.char(codepoint)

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
        if self.panel.visible:   # ctrl+click on a slider: type a value
            self.ui.modifiers(_held(mods))
        if action == glfw.PRESS:
            self.press(names[button], x, y)
        elif action == glfw.RELEASE:
            self.release(names[button])

    def _glfw_cursor(self, window, x, y):
        self.cursor(*self._window_to_pixels(x, y))

    def _glfw_scroll(self, window, dx, dy):
        self.scroll(dy, *self._cursor)

    def _framebuffer_size(self):
        import glfw

        fw, fh = glfw.get_framebuffer_size(self.window)
        return (max(int(fw), 1), max(int(fh), 1))
