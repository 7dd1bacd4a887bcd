"""What the viewer hands out: screenshots of the window (P, SIGUSR1, ``--screenshot``), the
URL state (U; ``render --url``) and the JSON run report (``--report``).
"""

from __future__ import annotations

import json
import os

import numpy as np

from shaderkit.errors import ShaderkitError


class ExportMixin:
    """Screenshots, the URL state and the report of a running viewer."""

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

    def _present_for_screenshot(self, path: str) -> None:
        """The last frame (as shown, text included) drawn once more and saved; tiles it lacked
        (streaming) are loaded first."""
        self._complete_last_frame()
        self._present(shot=path)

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

    def write_report(self) -> None:
        if not self.options.report:
            return
        doc = {"frames": self.frames, "frame_times": [round(t, 5) for t in self.frame_times],
               "clock_start": self._start,   # time.perf_counter() (CLOCK_MONOTONIC) at t = 0
               "frame_ms": list(self.frame_ms),
               "frame_pending": list(self.frame_pending),   # tiles each frame lacked (streaming)
               "frame_cameras": self.frame_cameras, "events": self.events, "quit": self._stop_reason,
               "continuous": self.continuous, "errors": self.shader_errors() if hasattr(self, "cache") else [],
               "camera": {"position": self.controller.position.tolist(),
                          "target": self.controller.target.tolist()},
               "overlay": self.state.overlay, "presets": self.slots,
               "state": {"ssao": self.state.ssao, "shadows": self.state.shadows,
                         "height_lines": self.state.height_lines, "quality": self.state.quality,
                         "day": None if self.state.day is None else self.state.day.isoformat(),
                         "minutes": self.state.minutes},
               "manifest": {"path": self.manifest_path, "error": self._manifest_error},   # as adopted
               # the panel's widgets as last laid out (pixels x, y, w, h): where a script clicks
               "panel": None if self.ui is None else {
                   "visible": self.panel.visible, "frames": self.ui.frames, "rects": self.ui.rects,
                   "choices": self.panel.choices.as_json(),   # its lists: programs.toml's sets, overlays
                   "window": self.ui.windows[0] if self.ui.windows else None}}
        try:
            with open(self.options.report, "w", encoding="utf-8") as fh:
                json.dump(doc, fh, indent=1)
        except OSError as err:
            raise ShaderkitError(f"cannot write {self.options.report}: {err.strerror or err}") from None
