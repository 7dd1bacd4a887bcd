"""Shader files on disk, watched for the viewer: the approach of the server's ``TreeWatcher``
(server/watch.py) on a plain thread instead of an event loop.

watchdog's observer calls back on its own thread; an event for a shader file (editor temp
files, dot files and backups are not: an atomic rename save shows up as its destination; the
``files`` given, e.g. programs.toml, count whatever their extension) is
noted with its time and wakes the window (``wake``, glfw's thread-safe empty event).  The
frame loop calls ``take()`` at each frame boundary: the changed paths once no event came for
``debounce_s`` (a burst of saves is one reload), else None.  Without inotify (its watch limit
reached) it polls every 0.25 s.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable

from watchdog.events import FileSystemEvent, FileSystemEventHandler
from watchdog.observers import Observer
from watchdog.observers.polling import PollingObserver

LOG = logging.getLogger("shaderkit.renderer.viewer")
SHADER_EXTENSIONS = (".glsl", ".vert", ".frag", ".geom", ".comp")
_IGNORED = {"opened", "closed_no_write"}


def is_shader_file(name: str, extensions=SHADER_EXTENSIONS) -> bool:
    """Names an editor leaves behind are never shader files (as server.snapshot.is_candidate)."""
    return not name.startswith(".") and not name.endswith("~") and name.endswith(tuple(extensions))


class _Handler(FileSystemEventHandler):
    def __init__(self, watcher: ShaderWatcher):
        self.watcher = watcher

    def on_any_event(self, event: FileSystemEvent) -> None:
        if event.event_type in _IGNORED or event.is_directory:
            return
        paths = [os.fsdecode(p) for p in (event.src_path, getattr(event, "dest_path", "")) if p]
        paths = [p for p in paths if is_shader_file(os.path.basename(p), self.watcher.extensions)
                 or os.path.abspath(p) in self.watcher.files]
        if paths:
            self.watcher._note(paths)


class ShaderWatcher:
    def __init__(self, root: str, wake: Callable[[], None] = lambda: None, *,
                 debounce_s: float = 0.03, extensions=SHADER_EXTENSIONS, files=()):
        self.root = os.path.abspath(root)
        self.files = frozenset(os.path.abspath(f) for f in files)   # watched whatever their name
        self.wake = wake
        self.debounce_s = debounce_s
        self.extensions = tuple(extensions)
        self._lock = threading.Lock()
        self._paths: set[str] = set()
        self._last = 0.0
        self.first_event: float | None = None   # perf_counter of the first event of a burst
        self._observer = None
        self.polling = False

    def start(self) -> ShaderWatcher:
        handler = _Handler(self)
        try:
            self._observer = self._started(Observer(), handler)
        except OSError as err:
            LOG.warning("file events unavailable (%s): polling %s every 0.25 s", err, self.root)
            self._observer = self._started(PollingObserver(timeout=0.25), handler)
            self.polling = True
        return self

    def _started(self, observer, handler):
        observer.daemon = True
        observer.schedule(handler, self.root, recursive=True)
        observer.start()
        return observer

    def _note(self, paths) -> None:
        now = time.perf_counter()
        with self._lock:
            if not self._paths:
                self.first_event = now
            self._paths.update(paths)
            self._last = now
        self.wake()

    @property
    def pending(self) -> bool:
        return bool(self._paths)

    def take(self) -> set[str] | None:
        """The paths changed in the last burst, once it has settled; None while none or not yet."""
        with self._lock:
            if not self._paths or time.perf_counter() - self._last < self.debounce_s:
                return None
            paths, self._paths = self._paths, set()
        return paths

    def stop(self) -> None:
        if self._observer is not None:
            self._observer.stop()
            self._observer.join(timeout=5)
            self._observer = None
