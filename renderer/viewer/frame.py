"""The viewer's frame: the settings of the view state, one ``Pipeline.render`` and the picture
presented on the window with the text overlay (HUD, statistics, shader errors) and the imgui
panel over it.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from shaderkit.renderer.scene.settings import RenderSettings

from .hud import ERROR_BG, ERROR_FG, Block, render_overlay

HUD_REFRESH_S = 0.25     # the frame-rate text changes at most this often
SCRIPT_DT = 1.0 / 30.0   # with --script, animation (and imgui) time advances this much per frame


class FrameMixin:
    """Draws and presents frames on ``window.WindowMixin``'s context."""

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
        return self.state.settings(self.base, self._sun_at, self.choices)

    def _will_compile(self, settings: RenderSettings) -> bool:
        axes = (tuple(sorted(settings.axis_values().items())), settings.ssao, settings.ssao_half_res,
                settings.csm and not settings.raymarch_shadows)
        new = axes not in self._seen_axes
        self._seen_axes.add(axes)
        return new and self.frames > 0

    def _draw(self) -> None:
        from shaderkit.renderer.gpu.program_cache import ProgramBuildError

        fw, fh = self._framebuffer_size()
        if (fw, fh) != self.controller.viewport:
            self.controller.set_viewport((fw, fh))
        settings = self.settings()
        if self._will_compile(settings) and self.frame_tex is not None:
            self._present(extra=["compiling ..."])   # the old picture while the driver works
        camera = self.controller.camera
        start = time.perf_counter()
        # tiles stream in (frames draw what has arrived, coarse stand-ins first), the first frame
        # too (the sky and whatever is loaded, at once); only a frame to be saved (P, SIGUSR1) waits
        shot = self._screenshot_next   # asked for before this frame began: it waits, and is saved
        wait = shot is not None
        try:
            frame = self.pipeline.render(camera, settings, wait=wait)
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
            self._last_compile = (f"compiled {s.compiles} program(s): driver link {s.driver_link_ms:.0f} ms, "
                                  f"first draw {s.driver_first_draw_ms:.0f} ms")
        self._show_image(frame.image)
        self.frame_pending.append(s.pending)
        self._present(shot=shot)
        self.frames += 1
        self.frame_times.append(self._now())
        self.frame_cameras.append(camera.position.tolist())
        self.dirty = False

    def _show_image(self, image) -> None:
        import moderngl

        h, w = image.shape[:2]
        if self.frame_tex is None or self.frame_tex.size != (w, h):
            if self.frame_tex is not None:
                self.frame_tex.release()
            self.frame_tex = self.ctx.texture((w, h), 3, alignment=1)
            self.frame_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.frame_tex.write(np.ascontiguousarray(image).tobytes(), alignment=1)

    def _complete_last_frame(self) -> None:
        """The last frame again with every tile loaded (waits), where it lacked some."""
        last = self.pipeline.last_frame
        if last is None or not last.stats.pending:
            return
        self._show_image(self.pipeline.render(last.camera, last.settings, wait=True).image)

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

    def _present(self, extra=(), shot: str | None = None) -> None:
        """The frame texture and the overlay on the window; ``shot``: saved as PNG too (a frame
        that waited for its tiles; a request that came in while a streamed frame was drawn waits
        for the next one)."""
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
        if self.panel.visible:
            self._ui_frame((fw, fh), extra)
            self.ui.draw((fw, fh))
        if shot and not extra:
            self._save_screen(shot)
            if self._screenshot_next == shot:
                self._screenshot_next = None
        glfw.swap_buffers(self.window)

    # -- the panel (panel_ui) ----------------------------------------------------------------------
    def _panel_status(self, extra=()) -> list[str]:
        """The panel's notes: a variant being compiled now, the last compile's driver times."""
        lines = ["compiling ..."] if any(str(e).startswith("compiling") for e in extra) else []
        if self._last_compile:
            lines.append(self._last_compile)
        recent = list(self.frame_ms)
        if recent:
            lines.append(f"frame {sum(recent) / len(recent):.0f} ms, {self.cache.stats.compiles} programs linked")
        return lines

    def _ui_frame(self, size, extra=()) -> None:
        if self.scripted:   # scripted runs repeat exactly: imgui's clock steps as the animations'
            dt = SCRIPT_DT
        else:
            now = self._now()
            dt, self._ui_time = now - self._ui_time, now
        if self.ui.frame(size, self._panel_status(extra), dt):
            self._ui_changed = True   # drawn at the next loop step, with the new settings

    def _settle_ui(self) -> None:
        """One imgui frame for scripted input just queued (it is not presented)."""
        if self.panel.visible:
            self._ui_frame(self._framebuffer_size())
