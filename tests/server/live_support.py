"""Helpers for the server tests: waiting for revisions and builds, and saving like editors do."""

from __future__ import annotations

import asyncio
import os
import time
from pathlib import Path

from shaderkit.bundle import variant_entry
from shaderkit.bundle import variant_names as bundle_variant_names
from shaderkit.server import keys

MANIFEST = """\
targets = ["gl330", "es300"]

[axes.MODE]
values = [0, 1, 2]
default = 0

[axes.FOG]
values = [0, 1]

[programs.main]
vertex = "main.vert"
fragment = "main.frag"
axes = ["MODE", "FOG"]

[programs.other]
fragment = "other.frag"
axes = ["FOG"]
"""

SOURCES = {
    "main.vert": "void main() { gl_Position = vec4(0.0); }\n",
    "main.frag": ('#ifdef GL_ES\nprecision highp float;\n#endif\n#include "lib/leaf.glsl"\n'
                  "out vec4 color;\nvoid main() {\n#if MODE == 1\n    color = vec4(leaf());\n"
                  "#elif MODE == 2\n    color = vec4(2.0);\n#else\n    color = vec4(0.0);\n#endif\n}\n"),
    "lib/leaf.glsl": "#pragma once\n// leaf\nfloat leaf() { return 0.5; }\n",
    "other.frag": ('#ifdef GL_ES\nprecision highp float;\n#endif\nout vec4 color;\n'
                   "void main() {\n#if FOG\n    color = vec4(1.0);\n#else\n    color = vec4(0.5);\n#endif\n}\n"),
}

SECRET = b"TOP-SECRET-OUTSIDE-THE-ROOT"


def write_project(root: Path, files: dict[str, str] | None = None) -> Path:
    for name, text in (files or {**SOURCES, "programs.toml": MANIFEST}).items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def stage_hash(doc: dict, program: str = "main", variant: str = "FOG=0,MODE=0", target: str = "es300",
               stage: str = "fragment") -> str:
    """The blob a client compiles for one stage of a variant, in either manifest format (the
    matrix format's blob is the stage's residual)."""
    return variant_entry(doc["programs"][program], variant, target)["stages"][stage]


def variant_names(doc: dict, program: str, target: str = "es300") -> list[str]:
    """The variant names a manifest lists for ``program`` at ``target``, in either format."""
    return bundle_variant_names(doc["programs"][program], target)


async def rebuild(holder):
    """Build now (test client, running server or app); the new revision or None."""
    return await getattr(holder, "app", holder)[keys.reloader].rebuild_now()


async def manifest_of(http, server) -> dict:
    async with http.get(server.url + "/manifest.json") as resp:
        assert resp.status == 200
        return await resp.json()


async def next_revision(http, server, since: int, timeout: float = 10.0) -> dict:
    """The manifest of the first revision newer than ``since`` (fails after ``timeout``)."""
    async with http.get(server.url + "/changes", params={"since": since, "timeout": timeout}) as resp:
        assert resp.status == 200, f"no revision after {since} within {timeout} s"
        return await resp.json()


async def settled(server, quiet: float = 0.25, timeout: float = 10.0) -> None:
    """Until no file event arrived for ``quiet`` seconds and no build is pending."""
    reloader = server.app[keys.reloader]
    deadline = time.monotonic() + timeout
    seen = -1
    while time.monotonic() < deadline:
        if reloader.events == seen:
            await reloader.idle()
            if reloader.events == seen:
                return
        seen = reloader.events
        await asyncio.sleep(quiet)
    raise AssertionError("the server never settled")


async def until(predicate, timeout: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


# -- how editors save --------------------------------------------------------------------------
def save_atomic(path: Path, text: str) -> None:
    """vim (backupcopy=no), sed -i, most IDEs: write a temp file, rename it over the target."""
    tmp = path.parent / f".{path.name}.tmp{os.getpid()}"
    tmp.write_text(text)
    os.replace(tmp, path)


def save_vim_backup(path: Path, text: str) -> None:
    """vim's default dance: probe file 4913, rename the original to x~, write anew, drop x~."""
    probe = path.parent / "4913"
    probe.write_text("")
    probe.unlink()
    backup = path.parent / (path.name + "~")
    os.replace(path, backup)
    path.write_text(text)
    backup.unlink()


def save_in_place(path: Path, text: str) -> None:
    with open(path, "w") as fh:
        fh.write(text)
