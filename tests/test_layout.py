"""The architecture as the tree shows it: layers import downwards only, the data layer has no GL.

Layers of ``shaderkit.renderer``, lowest first (renderer/__init__.py draws them); ``reference``
sits beside the runtime and is imported by none of it.  Imports are read from the source (every
``import`` statement, also inside functions), so a lazy import counts like a top-level one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PARTS = {"shaderkit.cli": ROOT / "cli", "shaderkit.server": ROOT / "server",
         "shaderkit.renderer": ROOT / "renderer", "shaderkit": ROOT / "shaderkit"}
RENDERER_LAYERS = ["errors", "terrain", "scene", "gpu", "reload", "contact_sheet", "render", "viewer"]


def _modules():
    for package, folder in PARTS.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("").parts
            if rel[-1] == "__init__":
                rel = rel[:-1]
            yield ".".join((package,) + rel), path


MODULES = dict(_modules())


def _imports(name: str, path: Path) -> set[str]:
    is_package = path.name == "__init__.py"
    here = name.split(".") if is_package else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = here[: len(here) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)
    return found


IMPORTS = {name: _imports(name, path) for name, path in MODULES.items()}


def _renderer_layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[:2] != ["shaderkit", "renderer"] or len(parts) < 3:
        return None
    return parts[2]


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _renderer_layer(m)))
def test_renderer_layers_import_downwards_only(module):
    layer = _renderer_layer(module)
    for target in IMPORTS[module]:
        other = _renderer_layer(target)
        if other is None or other == layer or target not in MODULES:
            continue
        if layer == "reference":
            assert other in RENDERER_LAYERS[:3], f"{module} (reference) imports {target}"
            continue
        assert other != "reference", f"{module} imports the test-only {target}"
        assert RENDERER_LAYERS.index(other) < RENDERER_LAYERS.index(layer), \
            f"{module} ({layer}) imports {target} ({other}), a higher layer"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _renderer_layer(m) in ("terrain", "scene")))
def test_data_and_scene_layers_never_import_gl(module):
    assert not {t for t in IMPORTS[module] if t.split(".")[0] in ("moderngl", "glcontext")}


def test_the_core_imports_no_face_of_it():
    """shaderkit's core (preprocess .. build) imports neither the server, the renderer nor the CLI."""
    faces = ("shaderkit.server", "shaderkit.renderer", "shaderkit.cli")
    for module, targets in IMPORTS.items():
        if module.startswith(faces):
            continue
        assert not [t for t in targets if t.startswith(faces)], module


def test_no_import_cycles_between_modules():
    graph = {m: {t for t in IMPORTS[m] if t in MODULES and t != m} for m in MODULES}
    # a package's __init__ importing its own modules is not a cycle through them
    for m in graph:
        graph[m] = {t for t in graph[m] if not m.startswith(t + ".")}
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                raise AssertionError(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_libraries_parse_no_command_lines():
    """argparse lives in cli/ (and the benchmarks); libraries take typed arguments."""
    offenders = [m for m in MODULES if not m.startswith("shaderkit.cli") and "argparse" in IMPORTS[m]]
    assert offenders == []
