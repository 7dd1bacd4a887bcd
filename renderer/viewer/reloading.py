"""The viewer's shader reloads: the file watcher or a served bundle started, edits staged and
swapped in at a frame boundary, F5, and the shader errors shown over the last good picture.
The watcher sees programs.toml too: its edits go to ``manifest_live`` after the shader swap.
"""

from __future__ import annotations

import os
import time


class ReloadMixin:
    """Keeps ``self.watcher`` / ``self.hot`` (at most one is set) and the program cache current."""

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
            self.watcher = ShaderWatcher(root, glfw.post_empty_event,
                                         files=(self.manifest_path,)).start()
            self.log(f"view: watching {root}")

    def _reload_all(self) -> None:
        self.cache.reload_from_disk(None)
        self._manifest_recheck = True   # and programs.toml, where it changed (or failed)
        self._reload_started = time.perf_counter()
        self._note("F5: reloading every shader from disk")

    def _frame_boundary(self) -> None:
        """Stage what changed on disk or on the server; swap it in before this frame."""
        if self.hot is not None:
            report = self.hot.frame_boundary()
            if report is not None:
                self._after_swap(report, time.perf_counter())
            return
        manifest_due, self._manifest_recheck = self._manifest_recheck, False
        if self.watcher is not None:
            paths = self.watcher.take()
            if paths:
                shaders = paths - {os.path.abspath(self.manifest_path)}
                manifest_due = manifest_due or self._manifest_due(paths, bool(shaders))
                self._event("files", paths=sorted(os.path.relpath(p, self.watcher.root) for p in paths),
                            first_event=round(self.watcher.first_event - self._start, 5))
                if shaders:
                    self._reload_started = self.watcher.first_event
                    self.cache.reload_from_disk(sorted(shaders))
        if self._reload_started is not None:
            report = self.cache.swap()
            self._after_swap(report, self._reload_started)
            self._reload_started = None
        if manifest_due:   # after the shader swap: it re-resolves every key from disk anyway
            self._apply_manifest()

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
        if self._manifest_error:
            errors.append(self._manifest_error)
        if self._variant_error:
            errors.append(self._variant_error)
        if self.hot is not None and self.hot.client.current is not None:
            for e in self.hot.client.current.errors:
                errors.append(f"server: {e.get('location') or ''}: {e.get('message')}")
        return errors
