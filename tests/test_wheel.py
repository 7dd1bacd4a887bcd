"""The wheel built from this tree works on its own: installed into a fresh virtual environment
(dependencies from the package index, as pip installs them), run from a folder with no shaders/.

The tree is copied first (without build outputs), so no stale ``build/`` is packed and the
working tree gets none.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import tomllib
import urllib.error
import urllib.request
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
# repository folder -> where the wheel has it
MAPPED = {"shaderkit": "shaderkit", "cli": "shaderkit/cli", "server": "shaderkit/server",
          "renderer": "shaderkit/renderer", "shaders": "shaderkit/shaders"}
SHIPPED_SUFFIXES = {".py", ".j2", ".glsl", ".vert", ".frag", ".toml"}
BUILD_OUTPUTS = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__",
                                       ".hypothesis", ".pytest_cache", ".ruff_cache", "output", "results")


def _run(cmd, timeout: int, **kw) -> subprocess.CompletedProcess:
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False, **kw)
    assert result.returncode == 0, f"{cmd} exited {result.returncode}:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("tree") / "shaderkit"
    shutil.copytree(ROOT, src, ignore=BUILD_OUTPUTS)
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)], 300)
    (path,) = out.glob("shaderkit-*.whl")
    return path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> tuple[Path, dict]:
    """(bin folder of a fresh venv with the wheel installed, the environment to run it in)."""
    venv = tmp_path_factory.mktemp("venv") / "env"
    _run([sys.executable, "-m", "venv", str(venv)], 120)
    _run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)], 600)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return venv / "bin", env


@pytest.fixture
def elsewhere(tmp_path) -> Path:
    """A working folder without shaders/ (and not the repository)."""
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    return folder


def test_the_wheel_holds_shaderkit_only_and_every_shipped_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    dist_info = {n.split("/")[0] for n in names if n.split("/")[0].endswith(".dist-info")}
    assert {n.split("/")[0] for n in names} == {"shaderkit"} | dist_info and len(dist_info) == 1
    for part in ("server/", "renderer/", "benchmarks/", "cli/", "cli.py", "shaders/", "tests/"):
        assert not [n for n in names if n.startswith(part)], part
    assert {"shaderkit/shaders/programs.toml", "shaderkit/shaders/tile.frag",
            "shaderkit/shaders/ubo/camera_config.glsl"} <= names
    expected = {f"{dest}/{p.relative_to(ROOT / folder).as_posix()}"
                for folder, dest in MAPPED.items() for p in (ROOT / folder).rglob("*")
                if p.is_file() and p.suffix in SHIPPED_SUFFIXES and "__pycache__" not in p.parts}
    shipped = {n for n in names if Path(n).suffix in SHIPPED_SUFFIXES and not n.startswith(tuple(dist_info))}
    assert shipped == expected  # nothing missing (a package left out of pyproject.toml), nothing stale
    entry_points = zipfile.ZipFile(wheel).read(f"{dist_info.pop()}/entry_points.txt").decode()
    assert "shaderkit = shaderkit.cli:main" in entry_points


def test_installed_imports_come_from_the_venv(installed, elsewhere):
    bin_dir, env = installed
    out = _run([str(bin_dir / "python"), "-c",
                "import shaderkit, shaderkit.resources as r; print(shaderkit.__file__); print(r.bundled_manifest())"],
               60, cwd=elsewhere, env=env).stdout.split()
    venv = bin_dir.parent.resolve()
    assert all(Path(p).resolve().is_relative_to(venv) for p in out), out
    assert Path(out[1]).is_file()


def test_render_from_another_folder(installed, elsewhere, gl_context):
    bin_dir, env = installed
    _run([str(bin_dir / "shaderkit"), "render", "--out", "x.png"], 300, cwd=elsewhere, env=env)
    png = elsewhere / "x.png"
    assert png.stat().st_size > 0
    image = np.asarray(Image.open(png).convert("RGB"))
    assert image.ndim == 3 and len(np.unique(image.reshape(-1, 3), axis=0)) > 100


def test_check_the_shipped_shaders(installed, elsewhere, gl_context, glslang_validator):
    bin_dir, env = installed
    result = _run([str(bin_dir / "shaderkit"), "check"], 300, cwd=elsewhere, env=env)
    stages = [p for p in (ROOT / "shaders").iterdir() if p.suffix in (".vert", ".frag")]
    assert re.search(rf"checked {len(stages)} text\(s\): 0 error\(s\)", result.stderr), result.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_the_shipped_shaders(installed, elsewhere):
    bin_dir, env = installed
    port = _free_port()  # serve --port 0 would not say which port it got
    server = subprocess.Popen([str(bin_dir / "shaderkit"), "serve", "--port", str(port)], cwd=elsewhere,
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline, manifest = time.monotonic() + 60, None
        while manifest is None or not manifest.get("programs"):
            assert server.poll() is None, server.stdout.read()
            assert time.monotonic() < deadline, "no manifest with programs within 60 s"
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/manifest.json", timeout=5) as r:
                    manifest = json.load(r)
            except (urllib.error.URLError, ConnectionError):
                time.sleep(0.2)
                continue
            time.sleep(0.1)
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=20)
        finally:
            server.kill()
            server.stdout.close()
    with open(ROOT / "shaders" / "programs.toml", "rb") as f:
        assert set(manifest["programs"]) == set(tomllib.load(f)["programs"])
    assert server.returncode in (0, -signal.SIGINT, 130)
