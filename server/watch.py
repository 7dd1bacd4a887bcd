"""The watchdog observer on the shader root, bridged into the event loop.

Watchdog calls back on its own thread; each relevant event is handed to the loop with
``loop.call_soon_threadsafe`` and nothing else happens there.  What an event means is not
decided here: any change under the root re-arms the debounce, and the rebuild compares
contents, so an atomic rename save (temp file, rename over), a burst of saves, a delete
followed by a re-create, or a no-op save all end in one snapshot of the settled tree.
"""

from __future__ import annotations

import asyncio
import logging
import os
import sys
from typing import Callable

from watchdog.events import FileSystemEvent, FileSystemEventHandler
from watchdog.observers import Observer
from watchdog.observers.polling import PollingObserver

from .snapshot import is_candidate

log = logging.getLogger("shaderkit.server")

# Opening and reading (our own snapshot reads included) changes nothing.
_IGNORED = {"opened", "closed_no_write"}


class _Bridge(FileSystemEventHandler):
    def __init__(self, loop: asyncio.AbstractEventLoop, callback: Callable[[str, tuple, bool], None],
                 extensions: tuple[str, ...]):
        self.loop = loop
        self.callback = callback
        self.extensions = extensions

    def on_any_event(self, event: FileSystemEvent) -> None:
        if event.event_type in _IGNORED:
            return
        paths = tuple(os.fsdecode(p) for p in (event.src_path, getattr(event, "dest_path", "")) if p)
        if not event.is_directory and event.event_type != "events_lost" and not any(
                is_candidate(os.path.basename(p), self.extensions) for p in paths):
            return   # vim's 4913, x~, .swp, sed's temp file: their rename shows up on its own
        try:
            self.loop.call_soon_threadsafe(self.callback, event.event_type, paths, event.is_directory)
        except RuntimeError:
            pass     # the loop closed during shut-down; nothing left to notify


class TreeWatcher:
    def __init__(self, root: str, extensions: tuple[str, ...]):
        self.root = os.path.realpath(root)
        self.extensions = extensions
        self._observer = None
        # inotify reports IN_CLOSE_WRITE, so a file still open for writing can be waited for
        self.reports_close = sys.platform.startswith("linux")

    def start(self, loop: asyncio.AbstractEventLoop, callback: Callable[[str, tuple, bool], None]) -> None:
        bridge = _Bridge(loop, callback, self.extensions)
        try:
            observer = self._started(Observer(), bridge)
        except OSError as err:   # inotify watch limit reached, or no inotify: poll instead
            log.warning("file events unavailable (%s): polling %s every 0.25 s", err, self.root)
            observer = self._started(PollingObserver(timeout=0.25), bridge)
            self.reports_close = False
        self._observer = observer

    def _started(self, observer, bridge):
        observer.daemon = True
        observer.schedule(bridge, self.root, recursive=True)
        observer.start()
        return observer

    def stop(self) -> None:
        """Blocking (joins the thread): call it off the loop."""
        if self._observer is not None:
            self._observer.stop()
            self._observer.join(timeout=5)
            self._observer = None
