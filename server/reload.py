"""Debounced rebuilds: events in, at most one build at a time, new revisions out.

::

    watcher thread --call_soon_threadsafe--> notify() --debounce--> _kick()
        --> worker thread: read_snapshot (Unstable? wait, retry) -> SnapshotBuilder.build
        --> event loop: RevisionStore.publish (a new revision, or errors kept beside the old one)

Events that arrive during a build re-arm the timer, and the build runs again afterwards, so
the last save always wins and no two builds overlap.  Nothing here raises into the loop: an
unexpected failure is logged once in full, then counted, and the served revision stays.
"""

from __future__ import annotations

import asyncio
import logging
import time
import traceback
from concurrent.futures import ThreadPoolExecutor

from .build import BuildResult, SnapshotBuilder, diagnostic_dict, render_diagnostic
from .config import ServerConfig
from .revisions import Revision, RevisionStore
from .snapshot import Snapshot, Unstable, read_snapshot

log = logging.getLogger("shaderkit.server")


class Reloader:
    def __init__(self, config: ServerConfig, store: RevisionStore):
        self.config = config
        self.store = store
        self.builder = SnapshotBuilder(config.manifest, config.variants, config.max_build_errors,
                                       config.max_file_bytes, config.format)
        self.executor: ThreadPoolExecutor | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._task: asyncio.Task | None = None
        self._again = False
        self._last_failure: str | None = None
        self._repeats = 0
        self._stopping = False
        self.track_writers = False          # set when the watcher reports closes (inotify)
        self.writing: set[str] = set()      # files modified and not closed since
        self._hold_until: float | None = None
        self.events = 0             # events seen (for the status page and tests)
        self.builds = 0

    def start(self) -> None:
        """One worker thread: builds never overlap, and the builder's memos need no lock."""
        self.executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="shaderkit-build")

    async def stop(self) -> None:
        self._stopping = True
        if self._timer is not None:
            self._timer.cancel()
        if self._task is not None:
            await asyncio.gather(self._task, return_exceptions=True)  # a build cannot be cut short
        if self.executor is not None:
            self.executor.shutdown(wait=True)
            self.executor = None

    # -- triggering (event loop) ------------------------------------------------------------
    def notify(self, kind: str = "modified", paths: tuple = (), is_directory: bool = False) -> None:
        """A file event: (re)start the debounce timer; note files still open for writing."""
        self.events += 1
        if self.executor is None or self._stopping:
            return
        if self.track_writers and not is_directory:
            if kind == "modified":
                self.writing.update(paths)
            elif kind in ("closed", "deleted", "moved"):
                self.writing.difference_update(paths[:1])
        self._arm(self.config.debounce_s)

    def _arm(self, delay: float) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._timer = asyncio.get_running_loop().call_later(delay, self._kick)

    def _kick(self) -> None:
        self._timer = None
        loop = asyncio.get_running_loop()
        if self.writing:
            # A writer that pauses longer than the debounce has not closed the file yet
            if self._hold_until is None:
                self._hold_until = loop.time() + self.config.settle_max_s
            if loop.time() < self._hold_until:
                self._arm(max(self.config.debounce_s, 0.01))
                return
            self.writing.clear()   # never closed (or a close we missed): go ahead
        self._hold_until = None
        if self._task is not None and not self._task.done():
            self._again = True
            return
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self) -> None:
        while True:
            self._again = False
            await self._build_and_publish()
            if not self._again or self._stopping:
                return

    async def rebuild_now(self) -> Revision | None:
        """Build at once (start-up, tests); waits for a running build first."""
        if self._task is not None and not self._task.done():
            await asyncio.gather(self._task, return_exceptions=True)
        return await self._build_and_publish()

    async def idle(self) -> None:
        """Until no build is pending or running (tests)."""
        while self._timer is not None or (self._task is not None and not self._task.done()):
            if self._task is not None and not self._task.done():
                await asyncio.gather(self._task, return_exceptions=True)
            else:
                await asyncio.sleep(self.config.debounce_s / 2 or 0.001)

    # -- one build ----------------------------------------------------------------------------
    async def _build_and_publish(self) -> Revision | None:
        result = await asyncio.get_running_loop().run_in_executor(self.executor, self._build_settled)
        self.builds += 1
        rev = self.store.publish(result)
        if rev is not None:
            log.info("revision %d: %d program(s), %d text(s), %d file(s) in %.0f ms", rev.number,
                     len(rev.programs), len(rev.blobs), len(rev.snapshot.files), result.seconds * 1e3)
            self._last_failure, self._repeats = None, 0
        elif not result.ok:
            self._report_failure("\n".join(render_diagnostic(d) for d in result.errors),
                                 f"build failed, still serving revision {self.store.current.number}")
        return rev

    def _build_settled(self) -> BuildResult:
        """Worker thread: a snapshot of a quiet tree (bounded wait), then the build."""
        try:
            return self.builder.build(self._settled_snapshot())
        except OSError as err:
            return self._failed(str(err))
        except Exception as err:  # noqa: BLE001 -- the server must outlive any build bug
            log.error("internal error while building:\n%s", "".join(traceback.format_exception(err)))
            return self._failed(f"internal error: {type(err).__name__}: {err}")

    def _failed(self, message: str) -> BuildResult:
        error = diagnostic_dict(severity="error", message=message, path=None, line=None, column=None,
                                included_from=(), source_text=None, kind="ServerError")
        return BuildResult(self.store.current.snapshot, None, errors=[error])

    def _settled_snapshot(self) -> Snapshot:
        cfg = self.config
        quiet_ns = int(cfg.debounce_s * 1e9)
        deadline = time.monotonic() + cfg.settle_max_s
        while True:
            try:
                snap = read_snapshot(cfg.root, extensions=cfg.extensions,
                                     max_file_bytes=cfg.max_file_bytes,
                                     max_tree_bytes=cfg.max_tree_bytes, max_files=cfg.max_files,
                                     quiet_ns=quiet_ns if time.monotonic() < deadline else 0)
                return snap
            except Unstable as why:
                if time.monotonic() >= deadline + cfg.settle_max_s:
                    raise OSError(f"the shader tree never settled: {why}") from None
                time.sleep(max(cfg.debounce_s, 0.005))

    def _report_failure(self, text: str, head: str = "build failed") -> None:
        # Logged once in full, then counted: a broken file saved repeatedly must not flood
        if text == self._last_failure:
            self._repeats += 1
            log.warning("%s (same errors, %d time(s) in a row)", head, self._repeats + 1)
            return
        self._last_failure, self._repeats = text, 0
        log.error("%s:\n%s", head, text)
