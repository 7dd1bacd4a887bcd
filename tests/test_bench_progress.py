"""``cli.py bench NAME``: progress on stderr (a bar on a terminal, one summary line otherwise),
stdout left to the results, and Ctrl-C: exit 130 at once without a traceback.

Real subprocesses of ``bench sun`` (numpy and pvlib, no GL): small, so the whole file takes
about ten seconds; the bounds are generous for a loaded 2-core machine.  Through the command
line (tests import nothing from benchmarks/; the hanging bench below is registered in its own
child process).
"""

from __future__ import annotations

import fcntl
import json
import os
import pty
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from tests.pty_support import read_until

ROOT = Path(__file__).resolve().parents[1]
CLI = ROOT / "cli.py"

pytest.importorskip("pvlib")  # bench sun's reference


def _env(tmp_path) -> dict:
    return dict(os.environ, SHADERKIT_BENCH_RESULTS=str(tmp_path / "results"), PYTHONPATH=str(ROOT))


def _wait_loaded(pid: int, library: str, timeout: float) -> None:
    """Until the process has mapped a shared object of ``library`` (its import has run)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if library in Path(f"/proc/{pid}/maps").read_text():
                return
        except OSError:
            break
        time.sleep(0.05)
    pytest.fail(f"{library} not loaded by {pid} within {timeout} s")


def _on_terminal(args, env):
    """Start ``args`` with stderr on a fresh pty (its own process group, as a shell's job)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=slave, cwd=ROOT, env=env,
                            start_new_session=True)
    os.close(slave)
    return proc, master


def test_not_a_terminal_one_summary_line_and_pure_json(tmp_path):
    proc = subprocess.run([sys.executable, str(CLI), "bench", "sun", "--instants", "2000", "--repeats", "2",
                           "--json"], capture_output=True, text=True, cwd=ROOT, env=_env(tmp_path), timeout=120)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)                 # nothing but the JSON on stdout
    assert res["instants"] == 2000
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "\r" not in proc.stderr, proc.stderr
    assert lines[0].startswith("bench sun: 6/6 step(s) in "), lines
    assert (tmp_path / "results" / "sun.json").exists()


def test_terminal_shows_a_bar_with_counts_and_eta_then_the_table(tmp_path):
    proc, master = _on_terminal([sys.executable, str(CLI), "bench", "sun", "--instants", "5000",
                                 "--repeats", "3"], _env(tmp_path))
    try:
        out, _ = proc.communicate(timeout=120)
        err = read_until(master, b"\0", 2).decode(errors="replace")
    finally:
        os.close(master)
    assert proc.returncode == 0, err
    assert "bench sun:" in err and "%|" in err and "/9 [" in err, err   # tqdm: counts, [elapsed<eta
    assert "<" in err.split("%|", 1)[1], err
    assert "bench sun: 9/9 step(s) in " in err, err    # and the summary once the bar is gone
    assert "%|" not in out.decode() and "instants/s" in out.decode()


@pytest.mark.parametrize("terminal", [True, False])
def test_ctrl_c_exits_130_at_once_without_traceback(tmp_path, terminal):
    args = [sys.executable, str(CLI), "bench", "sun", "--instants", "20000", "--repeats", "500"]
    if terminal:
        proc, master = _on_terminal(args, _env(tmp_path))
        err = read_until(master, b"%|", 60)       # the bar: the measurement has started
        assert b"%|" in err, err
        time.sleep(0.3)
    else:
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                                env=_env(tmp_path), start_new_session=True)
        _wait_loaded(proc.pid, "pandas", 60)         # bench sun's main has imported pvlib
        time.sleep(0.5)                              # measuring: 500 x 3 repeats, minutes
        assert proc.poll() is None
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)               # what a terminal's Ctrl-C does: the group
    try:
        out, rest = proc.communicate(timeout=30)
    finally:
        stopped = time.monotonic() - sent
        if terminal:
            rest = read_until(master, b"\0", 1)
            os.close(master)
    text = (err + rest if terminal else rest).decode(errors="replace")
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert out == b""                                # no half table
    assert stopped < 3.0, stopped
    assert not (tmp_path / "results" / "sun.json").exists()


HANGING_BENCH = """
import sys, time, types
import benchmarks
mod = types.ModuleType("hang_bench")
def main(argv):
    with benchmarks.steps("hang", 10):
        try:
            print("started", file=sys.stderr, flush=True)
            time.sleep(60)
        finally:
            time.sleep(60)   # a clean-up that never ends
mod.main = main
sys.modules["hang_bench"] = mod
benchmarks.BENCHMARKS["hang"] = "hang_bench"
from shaderkit.cli import main as cli
sys.exit(cli(["bench", "hang"]))
"""


def test_ctrl_c_ends_a_hanging_clean_up_after_the_grace_period(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", HANGING_BENCH], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT, env=_env(tmp_path), start_new_session=True)
    assert proc.stderr.readline() == b"started\n"
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)               # a second Ctrl-C: ignored, no traceback
    _, err = proc.communicate(timeout=30)
    stopped = time.monotonic() - sent
    assert proc.returncode == 130, err
    assert b"Traceback" not in err, err
    assert 0.8 < stopped < 3.0, stopped

