"""Where the shaders that ship with shaderkit are, in a checkout and in an installed wheel.

The repository keeps them in ``shaders/`` beside the code; the package maps that folder to
``shaderkit.shaders``.  Its location comes from the import system's spec, so nothing is
imported from it (no ``__pycache__`` appears in a folder the server watches).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

MANIFEST_NAME = "programs.toml"


def bundled_shader_root() -> Path:
    """The folder of the shipped shaders (``shaders/`` in a checkout)."""
    spec = importlib.util.find_spec("shaderkit.shaders")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("the shipped shaders (shaderkit.shaders) are not installed")
    return Path(next(iter(spec.submodule_search_locations)))


def default_shader_root(cwd: Path | None = None) -> Path:
    """``./shaders`` when the working folder has a project of its own, else the shipped shaders."""
    local = (cwd or Path.cwd()) / "shaders"
    if (local / MANIFEST_NAME).is_file():
        return local
    return bundled_shader_root()


def bundled_manifest() -> Path:
    return bundled_shader_root() / MANIFEST_NAME
