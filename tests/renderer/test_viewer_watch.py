"""``view --watch URL`` in a real window under Xvfb: a real ``cli.py serve`` on a free loopback
port serves a temporary copy of the shaders; an edit of its compose.frag reaches the window's
pixels through the server (the viewer itself compiles the shipped shaders, so only the served
revision can change the picture); a broken edit shows the mapped error and keeps the last
good picture; the fix brings the first picture back."""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from tests.renderer.test_viewer import PROJECT, _edit, _Viewer, break_fix_and_quit, display  # noqa: F401 - a fixture

pytestmark = pytest.mark.slow   # a server and a window: seconds


class _Server:
    """``cli.py serve --port 0`` on a shader folder; its URL read from the line it logs."""

    def __init__(self, root):
        self.proc = subprocess.Popen([sys.executable, str(PROJECT / "cli.py"), "serve", "--root", str(root),
                                      "--port", "0"], cwd=root.parent, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        found = threading.Event()
        self.url = None

        def read():
            for line in self.proc.stdout:
                self.lines.append(line.rstrip("\n"))
                m = re.search(r"on (http://127\.0\.0\.1:(\d+))/", line)
                if m and self.url is None:
                    self.url = m[1]
                    found.set()

        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()
        if not found.wait(30):
            self.close()
            raise AssertionError("serve logged no URL:\n" + "\n".join(self.lines))

    def close(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._reader.join(10)
        self.proc.stdout.close()
        return self.proc.returncode


def test_watch_url_edits_on_the_server_show_in_the_window(display, tmp_path, gl_context):  # noqa: F811
    from shaderkit.resources import bundled_shader_root

    shaders = tmp_path / "shaders"
    shutil.copytree(bundled_shader_root(), shaders, ignore=shutil.ignore_patterns("__pycache__", "__init__.py"))
    compose = shaders / "compose.frag"
    server = _Server(shaders)
    report_path = tmp_path / "report.json"
    viewer = _Viewer(display, tmp_path, "--watch", server.url + "/", "--report", str(report_path))
    try:
        viewer.wait_for("view: ready")
        viewer.wait_for(f"following {server.url}/")
        viewer.wait_for("compiled 3 program(s)")
        viewer.wait_for("view: shaders unchanged")   # the first revision: the texts it compiled already
        original = viewer.snap()

        mark = len(viewer.lines)
        saved = time.monotonic()
        _edit(compose, "out_color = vec4(colour, 1.0);", "out_color = vec4(colour.bgr, 1.0);")
        _, seen = viewer.wait_for("reloaded compose", mark)
        swapped = viewer.snap()
        assert np.array_equal(swapped, original[..., ::-1]), "the served compose draws (channels swapped)"

        line = break_fix_and_quit(viewer, compose, swapped, original)
    finally:
        viewer.close()
        assert server.close() in (0, 130), "\n".join(server.lines)
    report = json.loads(report_path.read_text())
    reloads = [e for e in report["events"] if e["kind"] == "reload"]
    failed = [e for e in reloads if e["failed"]]
    assert failed and any(f"compose.frag:{line}:" in text and "colour_missing" in text
                          for text in failed[0]["failed"].values()), failed
    assert not report["errors"], "the fix cleared the error"
    print(f"served edit to swap: {seen - saved:.2f} s")
