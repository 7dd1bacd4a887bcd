"""``check --variants`` on Dask distributed: a real scheduler and workers on loopback, the cache.

Everything runs real processes (``dask scheduler``, ``dask worker``, ``python cli.py``) bound
to 127.0.0.1; each test stops what it starts.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from shaderkit.build import IncrementalBuilder
from shaderkit.check import check_variants
from shaderkit.compilers import CompilerSet
from shaderkit.errors import UsageError

from .test_variants import MANIFEST

pytestmark = pytest.mark.slow   # real schedulers and workers: ~30 s, not in the fast loop

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent

# the manifest of the variant tests; its main.frag here has a planted error under MODE == 2

FRAG = """\
#ifdef GL_ES
precision highp float;
#endif
out vec4 color;
void main() {
#if MODE == 2
    color = vec4(undefined_thing);
#else
    color = vec4(float(MODE));
#endif
}
"""
ERROR_LINE = 7

OTHER = ("#ifdef GL_ES\nprecision highp float;\n#endif\nout vec4 color;\n"
         "void main() {\n#if FOG\n    color = vec4(1.0);\n#else\n    color = vec4(0.5);\n#endif\n}\n")
SOURCES = {"main.vert": "void main() { gl_Position = vec4(0.0); }\n", "main.frag": FRAG, "other.frag": OTHER}
PROGRAMS = 2 * (3 + 2)   # targets x (main's MODE values + other's FOG values)

# one program per K value (K == 7 does not compile): enough batches to kill a worker mid-run
MANY = """\
targets = ["gl330"]

[axes.K]
values = [{values}]
default = 0

[programs.many]
vertex = "main.vert"
fragment = "many.frag"
axes = ["K"]
"""
MANY_FRAG = ("out vec4 color;\nvoid main() {\n#if K == 7\n    color = vec4(broken);\n#else\n"
             "    color = vec4(float(K) / 128.0);\n#endif\n}\n")


def _write(root: Path, files: dict) -> Path:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root / "programs.toml"


@pytest.fixture
def small(tmp_path, gl_context, glslang_validator):
    return _write(tmp_path / "small", {**SOURCES, "programs.toml": MANIFEST})


@pytest.fixture
def many(tmp_path, gl_context, glslang_validator):
    values = ", ".join(map(str, range(48)))
    return _write(tmp_path / "many", {"main.vert": SOURCES["main.vert"], "many.frag": MANY_FRAG,
                                      "programs.toml": MANY.format(values=values)})


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=2)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture
def cluster(tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes: (address, [worker Popen])."""
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    procs = []
    try:
        procs.append(subprocess.Popen(
            [BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", sched_file], stdout=log, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 30
        while not (sched_file.exists() and sched_file.stat().st_size):
            assert time.monotonic() < deadline and procs[0].poll() is None, "scheduler did not start"
            time.sleep(0.05)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):  # no nanny: the worker is the process we kill
            procs.append(subprocess.Popen(
                [BIN / "dask", "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                 "--host", "127.0.0.1", "--no-dashboard"], stdout=log, stderr=subprocess.STDOUT))
        from distributed import Client
        with Client(address, timeout=10) as client:
            client.wait_for_workers(2, timeout=30)
        yield address, procs[1:]
    finally:
        _stop(procs)
        log.close()


def _key(d) -> tuple:
    return (d.severity, d.message, d.path, d.line, d.column, d.variants)


def _sequential(manifest) -> list[tuple]:
    """What a direct compile of each unique program gives (the path before Dask), unlabelled."""
    builds = IncrementalBuilder(str(manifest), variants="all").build()
    seen, out, compilers = set(), [], CompilerSet()
    for (_, target), b in sorted(builds.items(), key=lambda kv: (kv[0][1], kv[1].program_hash)):
        if (target, b.program_hash) not in seen:
            seen.add((target, b.program_hash))
            out += [(d.severity, d.message, d.path, d.line, d.column)
                    for d in compilers.compile(b.units, target)]
    return sorted(out)


def test_error_through_scheduler_names_every_sharing_variant(small, cluster, tmp_path):
    address, _ = cluster
    report = check_variants(str(small), "all", scheduler=address, use_cache=False, progress=False)
    assert report.compiled == report.checked == PROGRAMS and report.workers == 2
    errors = [d for d in report.errors if d.path]
    assert errors and {(Path(d.path).name, d.line) for d in errors} == {("main.frag", ERROR_LINE)}
    for d in errors:
        target = "es300" if "es300" in d.message else "gl330"
        assert len(d.variants) == 8 and all("MODE=2" in v for v in d.variants)
        assert d.message.endswith(" and 5 more]") and f"[{target}: " in d.message
    out = json.loads(__import__("shaderkit.diagnostics", fromlist=["x"]).format_json(report.diagnostics))
    assert all(len(o["variants"]) == 8 for o in out)


def test_killed_worker_is_retried_and_the_report_is_complete(many, cluster):
    address, workers = cluster
    killed = []

    def progress(done, total):
        if not killed:
            workers[0].kill()
            killed.append(done)

    report = check_variants(str(many), "all", scheduler=address, use_cache=False, progress=progress)
    assert killed and killed[0] < report.compiled == 48
    local = check_variants(str(many), "all", jobs=2, use_cache=False, progress=False)
    assert sorted(map(_key, report.diagnostics)) == sorted(map(_key, local.diagnostics))
    broken = [d for d in report.errors if d.path]
    assert {(Path(d.path).name, d.line, d.variants) for d in broken} == {("many.frag", 4, ("many[K=7]",))}


def test_local_cluster_gives_the_sequential_report(small):
    report = check_variants(str(small), "all", jobs=2, use_cache=False, progress=False)
    got = sorted((d.severity, d.message.rsplit(" [", 1)[0], d.path, d.line, d.column)
                 for d in report.diagnostics)
    assert got == _sequential(small) and report.workers == 2 and report.errors


def test_cache_rerun_and_comment_only_edit_compile_nothing(small, tmp_path):
    cache = tmp_path / "cache"
    first = check_variants(str(small), "all", jobs=1, cache_dir=str(cache), progress=False)
    assert first.compiled == PROGRAMS and first.cached == 0
    again = check_variants(str(small), "all", jobs=1, cache_dir=str(cache), progress=False)
    assert again.compiled == 0 and again.cached == PROGRAMS and again.workers == 0
    assert list(map(_key, again.diagnostics)) == list(map(_key, first.diagnostics))
    # comments in a clean program's file: same programs, nothing compiled
    other = small.parent / "other.frag"
    other.write_text("// a comment-only edit\n" + other.read_text().replace("(1.0);", "(1.0); /* one */"))
    edited = check_variants(str(small), "all", jobs=1, cache_dir=str(cache), progress=False)
    assert edited.compiled == 0 and edited.cached == PROGRAMS
    # a comment above the error: the failing programs are compiled again, and the error moves
    frag = small.parent / "main.frag"
    frag.write_text("// one more line\n" + frag.read_text())
    moved = check_variants(str(small), "all", jobs=1, cache_dir=str(cache), progress=False)
    assert moved.compiled == 2 and moved.cached == PROGRAMS - 2
    assert {d.line for d in moved.errors if d.path} == {ERROR_LINE + 1}
    entries = list(cache.rglob("*.json"))
    assert len(entries) == PROGRAMS and not list(cache.rglob("*.tmp"))


def test_unreachable_scheduler_is_a_usage_error_within_5_s(small):
    start = time.monotonic()
    with pytest.raises(UsageError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:1"):
        check_variants(str(small), "all", scheduler="tcp://127.0.0.1:1", use_cache=False)
    assert time.monotonic() - start < 5
    start = time.monotonic()
    proc = subprocess.run([sys.executable, ROOT / "cli.py", "check", "--root", small.parent, "--variants",
                           "all", "--scheduler", "tcp://127.0.0.1:1"], capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2 and time.monotonic() - start < 6
    assert "cannot reach the Dask scheduler" in proc.stderr and "Traceback" not in proc.stderr


def test_ctrl_c_stops_fast_with_130_and_no_traceback(many, tmp_path):
    proc = subprocess.Popen([sys.executable, ROOT / "cli.py", "check", "--root", many.parent, "--variants",
                             "all", "--no-cache", "--jobs", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        me = psutil.Process(proc.pid)
        deadline = time.monotonic() + 30
        while len([c for c in me.children() if "python" in c.name()]) < 2:  # the two workers
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            time.sleep(0.05)
        time.sleep(1.0)
        family = me.children(recursive=True)
        start = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)   # what a terminal's Ctrl-C does: the whole group
        _, err = proc.communicate(timeout=10)
        elapsed = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert elapsed < 1.5, elapsed
    _, alive = psutil.wait_procs(family, timeout=3)
    assert not alive
