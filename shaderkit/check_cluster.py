"""``check --variants`` on Dask distributed: batches of programs to workers, a disk cache.

The client has already preprocessed every program (``IncrementalBuilder``); it ships the
units themselves (pickled, zlib-compressed: the texts repeat a lot), so workers need the
installed shaderkit and the compilers, not the shader folder.  Each worker process keeps one
``CompilerSet`` (one EGL context) for its life.

Cache entries live under ``<dir>/<k[:2]>/<k>.json``, ``k`` = sha256 of (program hash, target,
driver identity).  A program's canonical hash ignores comments, but its diagnostics carry
lines of the text that was compiled: an entry with diagnostics is used only for the same
exact texts and files, an entry without any for every text of the program.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pickle
import shutil
import signal
import subprocess
import tempfile
import threading
import time
import zlib
from pathlib import Path

from .compilers import CompilerSet
from .diagnostics import Diagnostic
from .errors import CompilerUnavailableError, UsageError

CACHE_FORMAT = "shaderkit-check-cache/1"
# the code that turns a driver log into located diagnostics: part of a cached result's identity
_CODE = ("check.py", "compilers.py", "diagnostics.py", "mesa_columns.py", "check_cluster.py")


# -- driver identity ------------------------------------------------------------------------
def _code_fingerprint() -> str:
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in _CODE:
        h.update(name.encode() + b"\0" + (here / name).read_bytes())
    return h.hexdigest()[:16]


def glslang_version() -> str:
    exe = shutil.which("glslangValidator")
    if exe is None:
        raise CompilerUnavailableError(
            "glslangValidator not found on PATH (install it: apt-get install glslang-tools)")
    out = subprocess.run([exe, "--version"], check=False, capture_output=True, text=True, timeout=30)
    return out.stdout.strip()


def driver_identity(compilers, target: str) -> str:
    """What decides a program's diagnostics besides its text: driver, validator, our code."""
    parts = [CACHE_FORMAT, _code_fingerprint(), "glslang " + glslang_version()]
    if not target.startswith("es"):  # gl330: Mesa, and glslang as the second opinion
        info = compilers.mesa().ctx.info
        parts.append(f"GL {info['GL_RENDERER']} / {info['GL_VERSION']}")
    return "\n".join(parts)


# -- worker side ----------------------------------------------------------------------------
_PER_PROCESS: dict = {}


def _state() -> dict:
    # keyed by process and thread: a GL context is current in the thread that made it

    key = (os.getpid(), threading.get_ident())
    if key not in _PER_PROCESS:
        _PER_PROCESS[key] = {"compilers": CompilerSet(), "identity": {}}
    return _PER_PROCESS[key]


def identities(targets) -> dict[str, str]:
    state = _state()
    for t in targets:
        if t not in state["identity"]:
            state["identity"][t] = driver_identity(state["compilers"], t)
    return {t: state["identity"][t] for t in targets}


def pack(programs: list) -> bytes:
    """[(ident, target, units)] -> the bytes one task carries."""
    return zlib.compress(pickle.dumps(programs, protocol=pickle.HIGHEST_PROTOCOL), 1)


def compile_batch(payload: bytes):
    """Worker task: ({target: identity}, [(ident, [Diagnostic])]) for a packed batch."""
    programs = pickle.loads(zlib.decompress(payload))
    compilers = _state()["compilers"]
    results = [(ident, compilers.compile(units, target)) for ident, target, units in programs]
    return identities(sorted({t for _, t, _ in programs})), results


# -- the disk cache -------------------------------------------------------------------------
def default_cache_dir() -> str:
    if env := os.environ.get("SHADERKIT_CACHE_DIR"):
        return env
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "shaderkit", "check")


def exact_hash(units: dict) -> str:
    """The exact texts and the files (path, content) they came from: what the lines refer to."""
    h = hashlib.sha256()
    for stage in sorted(units):
        u = units[stage]
        h.update(f"{stage}\0{u.text_hash}\0{sorted(u.files.items())}\n".encode())
    return h.hexdigest()


class DiskCache:
    def __init__(self, directory: str):
        self.dir = directory
        try:
            os.makedirs(directory, exist_ok=True)
        except OSError as err:
            raise UsageError(f"cannot use cache folder {directory}: {err.strerror}") from None

    def _path(self, phash: str, target: str, identity: str) -> str:
        k = hashlib.sha256(f"{phash}\n{target}\n{identity}".encode()).hexdigest()
        return os.path.join(self.dir, k[:2], k + ".json")

    def get(self, phash, target, identity, exact) -> list[Diagnostic] | None:
        try:
            with open(self._path(phash, target, identity), encoding="utf-8") as fh:
                entry = json.load(fh)
            diags = [Diagnostic.from_json(d) for d in entry["diagnostics"]]
        except (OSError, ValueError, KeyError, TypeError):
            return None  # missing or unreadable: compile again
        if diags and entry.get("exact") != exact:
            return None  # lines of another text of the same program
        return diags

    def put(self, phash, target, identity, exact, diags: list[Diagnostic]) -> None:
        path = self._path(phash, target, identity)
        entry = {"format": CACHE_FORMAT, "program": phash, "target": target, "exact": exact,
                 "diagnostics": [d.to_json() for d in diags]}
        try:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(entry, fh)
            os.replace(tmp, path)  # readers see the old entry or the new one, never half
        except OSError:
            pass  # a cache that cannot be written costs time, not correctness


# -- the cluster ----------------------------------------------------------------------------
CONNECT_TIMEOUT = 3.0   # seconds to reach a --scheduler: the error comes well within 5 s


def _quiet_dask() -> None:
    # our errors say what went wrong; Dask's own log lines (and tracebacks, e.g. a comm closed
    # under Ctrl-C) would only add noise.  Importing distributed sets its loggers from dask's
    # config (INFO), so the levels are set after the import; the config variable also reaches the
    # worker processes, whose stderr is ours.
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "critical")
    import distributed  # noqa: F401

    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class Cluster:
    """A Dask client on ``scheduler`` (an address) or on a new LocalCluster of ``jobs`` workers."""

    def __init__(self, scheduler: str | None, jobs: int):
        _quiet_dask()
        from distributed import Client, LocalCluster

        self.local = None
        self._pids: set[int] = set()   # our worker processes
        if scheduler is None:
            # no dashboard; the scheduler's small HTTP server on any free loopback port
            self.local = LocalCluster(
                n_workers=0, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, worker_dashboard_address=None, silence_logs=logging.CRITICAL,
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            try:
                self.client = Client(self.local, set_as_default=False)
                self._spawn_ignoring_sigint(jobs)
                self.client.wait_for_workers(jobs, timeout=120)
            except BaseException:  # Ctrl-C while they start, too: leave no worker behind
                self.kill_local_workers()
                self.close()
                raise
            return
        if "://" not in scheduler:
            scheduler = "tcp://" + scheduler   # HOST:PORT, as dask worker takes it
        if not scheduler.startswith(("tcp://", "tls://")) or not scheduler.split("://", 1)[1]:
            raise UsageError(f"--scheduler {scheduler!r}: expected an address like tcp://HOST:8786")
        try:
            self.client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError) as err:
            raise UsageError(f"cannot reach the Dask scheduler at {scheduler} within "
                             f"{CONNECT_TIMEOUT:g} s: {err}") from None
        try:
            self.client.wait_for_workers(1, timeout=10)
        except (TimeoutError, OSError):
            self.close()
            raise UsageError(f"the Dask scheduler at {scheduler} has no workers "
                             "(start some: dask worker --nthreads 1 --nworkers N ADDRESS)") from None

    def _spawn_ignoring_sigint(self, jobs: int) -> None:
        """Start the workers with SIGINT ignored (inherited through exec): a terminal's Ctrl-C
        reaches only us, and each worker prints no traceback.  Ignored only while they spawn."""
        import multiprocessing

        if threading.current_thread() is not threading.main_thread():
            self.local.scale(jobs)
            return
        before = {p.pid for p in multiprocessing.active_children()}
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            self.local.scale(jobs)   # the cluster's own thread spawns them
            deadline = time.monotonic() + 30
            while len(self._pids) < jobs and time.monotonic() < deadline:
                self._pids = {p.pid for p in multiprocessing.active_children()} - before
                time.sleep(0.005)
        finally:
            signal.signal(signal.SIGINT, old)

    @property
    def workers(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def identities(self, targets) -> dict[str, str] | None:
        """The workers' driver identity per target; None where they do not all agree."""
        found = self.client.run(identities, list(targets), on_error="ignore")
        values = {json.dumps(v, sort_keys=True) for v in found.values() if isinstance(v, dict)}
        return json.loads(values.pop()) if len(values) == 1 else None

    def submit(self, payload: bytes, key: str):
        # a batch whose worker died is rerun elsewhere by the scheduler (allowed-failures)
        return self.client.submit(compile_batch, payload, key=key, retries=1, pure=False)

    def kill_local_workers(self) -> None:
        """Ctrl-C: end our worker processes at once rather than wait for a polite shutdown."""
        if self.local is None:
            return
        pids = set(self._pids)
        for nanny in list(self.local.workers.values()):  # also any the nannies restarted
            proc = getattr(getattr(nanny, "process", None), "process", None)
            if getattr(proc, "pid", None):
                pids.add(proc.pid)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass

    def close(self) -> None:
        try:
            if hasattr(self, "client"):
                self.client.close(timeout=2)
        except Exception:  # shutting down: nothing left to report
            pass
        if self.local is not None:
            try:
                self.local.close(timeout=2)
            except Exception:
                pass
