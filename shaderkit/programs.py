"""The program manifest (``shaders/programs.toml``): programs, their stage files, variant axes.

Format (documented in the README)::

    targets = ["gl330", "es300"]          # targets to build (default: both)

    [axes.OVERLAY_MODE]                   # a variant axis: one define, its allowed values
    values = [0, 1, 2, 3, 4, 5, 100, 101, 102, 103]
    default = 0
    targets = ["gl330", "es300"]          # optional: where the axis applies (default: all)
    doc = "what it switches"

    [programs.tile]
    vertex = "tile.vert"                  # stage files, relative to the manifest's folder
    fragment = "tile.frag"
    axes = ["OVERLAY_MODE", "NORMAL_MODE"]

Every error names the manifest, and for TOML syntax errors its line and column.
"""

from __future__ import annotations

import difflib
import os
import re
import tomllib
from dataclasses import dataclass, field

from .errors import ManifestError, Site
from .preprocess import check_define_name, parse_target
from .variant_sets import ManifestSites, SceneModel, parse_scene_model

__all__ = ["Axis", "Manifest", "ManifestError", "Program", "load_manifest", "parse_manifest"]

STAGES = ("vertex", "fragment", "geometry", "compute")
STAGE_SUFFIX = {"vertex": ".vert", "fragment": ".frag", "geometry": ".geom", "compute": ".comp"}
DEFAULT_TARGETS = ("gl330", "es300")


@dataclass(frozen=True)
class Axis:
    name: str
    values: tuple[int, ...]
    default: int
    targets: tuple[str, ...] | None = None   # None: every target
    doc: str = ""

    def applies_to(self, target: str) -> bool:
        return self.targets is None or target in self.targets


@dataclass(frozen=True)
class Program:
    name: str
    stages: dict[str, str]            # stage -> path relative to the root
    axes: tuple[Axis, ...]

    def axis(self, name: str) -> Axis | None:
        return next((a for a in self.axes if a.name == name), None)


@dataclass
class Manifest:
    path: str
    root: str
    targets: tuple[str, ...]
    axes: dict[str, Axis]
    programs: dict[str, Program] = field(default_factory=dict)
    scenes: SceneModel | None = None      # constraints, toggles and variant sets

    def stage_path(self, program: Program, stage: str) -> str:
        return os.path.join(self.root, program.stages[stage])

    def check_defines(self, defines: dict, program: Program | None = None) -> None:
        """Strict: every name must be a declared axis, every value in its list."""
        for name, value in defines.items():
            axis = self.axes.get(name)
            if axis is None:
                raise ManifestError(f"unknown define {name}{_hint(name, self.axes)}: no program "
                                    f"in {self.path} declares it", None)
            if _as_int(value) not in axis.values:
                raise ManifestError(f"{name}={value} is not one of its values {list(axis.values)}", None)
            if program is not None and program.axis(name) is None:
                raise ManifestError(f"program {program.name} has no axis {name} "
                                    f"(its axes: {', '.join(a.name for a in program.axes) or 'none'})", None)


def _as_int(value) -> int | None:
    try:
        return int(str(value), 0)
    except ValueError:
        return None


def _hint(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _toml_site(path: str, err: tomllib.TOMLDecodeError) -> Site:
    m = re.search(r"\(at line (\d+), column (\d+)\)", str(err))
    return Site(path, int(m.group(1)), int(m.group(2))) if m else Site(path, 1)


def load_manifest(path: str) -> Manifest:
    path = os.path.abspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except OSError as err:
        raise ManifestError(f"cannot read {path}: {err.strerror}", None) from None
    except UnicodeDecodeError as err:
        raise ManifestError(f"cannot read {path}: not UTF-8 ({err.reason})", None) from None
    except tomllib.TOMLDecodeError as err:
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(err))
        raise ManifestError(f"malformed TOML: {msg}", _toml_site(path, err)) from None
    return parse_manifest(data, path, text)


def parse_manifest(data: dict, path: str, text: str = "") -> Manifest:
    """``text`` (the manifest's source) lets errors in constraints and sets name their line."""
    site = Site(path, 1)
    root = os.path.dirname(path)
    unknown_keys = set(data) - {"targets", "axes", "programs", "toggles", "sets"}
    if unknown_keys:
        raise ManifestError(f"unknown top-level key(s) {sorted(unknown_keys)}", site)
    targets = tuple(_str_list(data.get("targets", list(DEFAULT_TARGETS)), "targets", site))
    for t in targets:
        _checked(lambda: parse_target(t), site)
    axes = {name: _parse_axis(name, spec, targets, site) for name, spec in _table(data, "axes", site).items()}
    manifest = Manifest(path, root, targets, axes)
    for name, spec in _table(data, "programs", site).items():
        if not isinstance(spec, dict):
            raise ManifestError(f"programs.{name} must be a table", site)
        extra = set(spec) - set(STAGES) - {"axes"}
        if extra:
            raise ManifestError(f"programs.{name}: unknown key(s) {sorted(extra)} "
                                f"(stages are {', '.join(STAGES)}; plus 'axes')", site)
        stages = {}
        for stage in STAGES:
            if stage in spec:
                rel = spec[stage]
                if not isinstance(rel, str):
                    raise ManifestError(f"programs.{name}.{stage} must be a file name", site)
                full = os.path.join(root, rel)
                if not os.path.isfile(full):
                    raise ManifestError(f"programs.{name}.{stage}: no such stage file {rel}", site)
                stages[stage] = rel
        if not stages:
            raise ManifestError(f"programs.{name} names no stage file", site)
        if "compute" in stages and len(stages) > 1:
            raise ManifestError(f"programs.{name}: a compute program has no other stages", site)
        axis_names = _str_list(spec.get("axes", []), f"programs.{name}.axes", site)
        prog_axes = []
        for axis_name in axis_names:
            if axis_name not in axes:
                raise ManifestError(f"programs.{name}: unknown axis {axis_name}{_hint(axis_name, axes)}", site)
            prog_axes.append(axes[axis_name])
        if len(set(axis_names)) != len(axis_names):
            raise ManifestError(f"programs.{name}: an axis is listed twice", site)
        manifest.programs[name] = Program(name, stages, tuple(prog_axes))
    manifest.scenes = parse_scene_model(data, axes, ManifestSites(path, text))
    return manifest


def _parse_axis(name, spec, targets, site) -> Axis:
    _checked(lambda: check_define_name(name), site)
    if not isinstance(spec, dict):
        raise ManifestError(f"axes.{name} must be a table", site)
    extra = set(spec) - {"values", "default", "targets", "doc", "when"}
    if extra:
        raise ManifestError(f"axes.{name}: unknown key(s) {sorted(extra)}", site)
    values = spec.get("values")
    if not isinstance(values, list) or not values or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise ManifestError(f"axes.{name}.values must be a non-empty list of integers", site)
    if len(set(values)) != len(values):
        raise ManifestError(f"axes.{name}.values has duplicates", site)
    default = spec.get("default", values[0])
    if isinstance(default, bool) or not isinstance(default, int) or default not in values:
        raise ManifestError(f"axes.{name}.default must be one of {values}", site)
    axis_targets = spec.get("targets")
    if axis_targets is not None:
        axis_targets = tuple(_str_list(axis_targets, f"axes.{name}.targets", site))
        for t in axis_targets:
            if t not in targets:
                raise ManifestError(f"axes.{name}.targets: {t} is not a built target {list(targets)}", site)
    doc = spec.get("doc", "")
    if not isinstance(doc, str):
        raise ManifestError(f"axes.{name}.doc must be a string", site)
    return Axis(name, tuple(values), default, axis_targets, doc)


def _table(data, key, site) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ManifestError(f"'{key}' must be a table", site)
    return value


def _str_list(value, what, site) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ManifestError(f"{what} must be a list of strings", site)
    return value


def _checked(fn, site):
    try:
        return fn()
    except ValueError as err:
        raise ManifestError(str(err), site) from None
