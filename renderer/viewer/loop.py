"""The viewer's loop: wait for input (or poll while anything moves), play due script events,
swap shader edits at the frame boundary, step the camera flight, draw; signals and clean shut-down.

On demand (F6): no frame is drawn while nothing changes; the loop sleeps in
glfwWaitEventsTimeout and is woken by input, the file watcher or a timer.
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections import deque

from .frame import SCRIPT_DT

IDLE_WAIT_S = 0.1        # on demand: the longest sleep (SIGTERM and a served bundle are seen then)


class LoopMixin:
    """``run``: the window opened, frames until a quit reason, everything closed."""

    def _wait(self) -> None:
        import glfw

        busy = (self.continuous or self.dirty or self.controller.flying or self._drag is not None
                or self._reload_started is not None or self._tiles_arrived() or self._ui_changed
                or (self.panel.visible and self.ui.pending))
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
        due = self.script.due(self.frames, self._now())
        if due:   # scripted input picks the picture (orbit pivot, zoom point, move speed): a
            self._complete_last_frame()   # complete one, so runs repeat exactly however tiles came
        for event in due:
            self._play(event)
        if self._ui_changed:   # the panel changed the state: the terrain is drawn again
            self._ui_changed = False
            self._touch()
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
        if self._tiles_arrived():   # streamed tiles came in: the picture changes
            self._arrivals_seen = self.pipeline.loader.arrivals
            self._touch()
        if any(until <= self._now() for until, _ in self.messages):
            self.messages = deque(((u, t) for u, t in self.messages if u > self._now()), maxlen=4)
            if self.show_hud:
                self._touch()
        if self.continuous or self.dirty:
            self._draw()
        elif self.panel.visible and self.ui.pending and self.frame_tex is not None:
            self._present()   # the panel alone (hover, a widget's input): the picture stays

    def _tiles_arrived(self) -> bool:
        loader = getattr(getattr(self, "pipeline", None), "loader", None)
        return loader is not None and loader.arrivals != self._arrivals_seen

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
                if getattr(self, "ui", None) is not None:
                    self.ui.release()
                self.present_vao.release()
                self.present.release()
                self.pipeline.release()
                self.cache.release()
                self.profiler.release()
            if self.window is not None:
                glfw.destroy_window(self.window)
                self.window = None
            glfw.terminate()
