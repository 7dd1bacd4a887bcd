"""Bundles and incremental rebuilds of a program manifest.

A bundle is reproducible (same input -> byte-identical output)::

    dist/manifest.json            program -> variant -> target -> stage -> text hash
    dist/blobs/<hash>.glsl        flattened texts, one per canonical hash (deduplicated)
    dist/origins/<hash>.json      their origin maps, paths relative to the shader root

``IncrementalBuilder`` keeps the resolved state and, after an edit, re-resolves only the
stage texts whose files (or include look-ups) the edit touches, and reports which programs
must be recompiled: those whose canonical text changed.
"""

from __future__ import annotations

import gc
import json
import os
from dataclasses import dataclass, field

from .errors import ShaderkitError, UsageError
from .preprocess import Preprocessor
from .programs import Manifest, load_manifest
from .source import directive_structure, identifiers
from .variants import VariantBuild, VariantKey, VariantResolver


def select_keys(resolver: VariantResolver, program, which) -> list[VariantKey]:
    """'all', 'defaults', or a list of {program, defines} requests (from a --variants FILE)."""
    if which == "all":
        return resolver.all_keys(program)
    if which == "defaults":
        return [resolver.key(program)]
    keys = [resolver.key(program, r.get("defines", {})) for r in which if r.get("program") == program.name]
    return sorted(set(keys))


def load_variant_requests(path: str) -> list[dict]:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError) as err:
        raise UsageError(f"cannot read variant list {path}: {err}") from None
    if not isinstance(data, list) or not all(isinstance(r, dict) and "program" in r for r in data):
        raise UsageError(f"{path}: expected a JSON list of {{\"program\": NAME, \"defines\": {{...}}}}")
    return data


@dataclass
class RebuildReport:
    changed_files: list[str]
    re_resolved: list[str] = field(default_factory=list)     # stage texts preprocessed again
    recompile: list[str] = field(default_factory=list)       # "variant@target" needing a new program
    programs: set[str] = field(default_factory=set)          # the new program hashes to compile
    unchanged: list[str] = field(default_factory=list)       # re-resolved but the same program
    reasons: dict[str, str] = field(default_factory=dict)
    manifest_reloaded: bool = False

    def summary(self) -> str:
        return (f"{len(self.changed_files)} file(s) changed: re-resolved {len(self.re_resolved)} stage "
                f"text(s), {len(self.programs)} program(s) to compile for {len(self.recompile)} variant(s), "
                f"{len(self.unchanged)} unchanged")


class IncrementalBuilder:
    def __init__(self, manifest_path: str, variants="all", targets=None):
        self.manifest_path = os.path.abspath(manifest_path)
        self.which = variants
        self.requested_targets = targets
        self.pp: Preprocessor | None = None
        self.builds: dict[tuple[VariantKey, str], VariantBuild] = {}
        self._load()

    def _load(self) -> None:
        manifest = load_manifest(self.manifest_path)
        if self.pp is None:
            self.pp = Preprocessor([manifest.root])
            self.resolver = VariantResolver(manifest, self.pp)
        self.manifest: Manifest = manifest
        self.resolver.manifest = manifest  # its memos stay valid: keyed by file and values
        self.targets = tuple(sorted(self.requested_targets or manifest.targets))

    def build(self) -> dict[tuple[VariantKey, str], VariantBuild]:
        self.builds = {}
        self.users: dict[int, set] = {}   # id(unit) -> the variants built from it
        for program in self.manifest.programs.values():
            for key in select_keys(self.resolver, program, self.which):
                for target in self.targets:
                    self._put((key, target), self.resolver.resolve(key, target))
        return self.builds

    def _put(self, ident, build: VariantBuild) -> None:
        self.builds[ident] = build
        for unit in build.units.values():
            self.users.setdefault(id(unit), set()).add(ident)

    def rebuild(self, changed_paths) -> RebuildReport:
        # latency matters here (save-to-screen): no collector pause over the whole build state
        enabled = gc.isenabled()
        gc.disable()
        try:
            return self._rebuild(changed_paths)
        finally:
            if enabled:
                gc.enable()

    def _rebuild(self, changed_paths) -> RebuildReport:
        changed = sorted({os.path.realpath(p) for p in changed_paths})
        report = RebuildReport(changed)
        old = self.builds
        if self.manifest_path in changed:
            old_programs = self.manifest.programs
            self._load()
            report.manifest_reloaded = True
            for name, program in self.manifest.programs.items():
                if old_programs.get(name) != program:
                    report.reasons[name] = "program declaration changed in the manifest"
        code_only = set()
        for path in changed:
            old_scan = self.pp.cache.invalidate(path)
            if old_scan is not None and path != self.manifest_path and self._code_only_edit(old_scan, path):
                code_only.add(path)
        report.reasons.update(self.resolver.invalidate_files(
            {p for p in changed if p != self.manifest_path}, keep_axis_scans=code_only))
        start = len(self.resolver.log)
        if report.manifest_reloaded:
            self.build()  # the keys themselves may have changed: walk the whole matrix
            touched = list(self.builds)
        else:
            self.builds = dict(old)
            touched = sorted({i for u in self.resolver.dropped for i in self.users.pop(id(u), ())},
                             key=lambda i: (str(i[0]), i[1]))
            for ident in touched:
                self._put(ident, self.resolver.resolve(*ident))
        report.re_resolved = self.resolver.log[start:]
        compiled = {b.program_hash for b in old.values()}
        for ident in touched:
            b, prev = self.builds[ident], old.get(ident)
            label = f"{ident[0]}@{ident[1]}"
            if b.program_hash not in compiled:
                report.recompile.append(label)
                report.programs.add(b.program_hash)
                report.reasons[label] = "new variant" if prev is None else "canonical text changed"
            elif prev is not None and any(prev.units[s] is not b.units[s] for s in b.units):
                report.unchanged.append(label)
        return report

    def _code_only_edit(self, old_scan, path: str) -> bool:
        """Same directives and no axis name gained or lost: which axes a stage sees is unchanged."""
        try:
            new_scan = self.pp.cache.get(path)
        except ShaderkitError:
            return False
        if directive_structure(old_scan) != directive_structure(new_scan):
            return False
        axes = set(self.manifest.axes)
        return not (identifiers(old_scan) ^ identifiers(new_scan)) & axes


def variant_name(key: VariantKey) -> str:
    return ",".join(f"{k}={v}" for k, v in key.values)


def bundle_document(builds: dict[tuple[VariantKey, str], VariantBuild], manifest: Manifest):
    """(programs part of manifest.json, {text hash: Unit}): the bundle, in memory.

    Blobs are addressed by their exact text: after a comment-only edit the program (canonical
    hash) stays the same, but the text and its line map are new, so errors map to the lines
    the file has now.
    """
    blobs: dict = {}
    programs: dict = {}
    for (key, target), build in sorted(builds.items(), key=lambda kv: (str(kv[0][0]), kv[0][1])):
        prog = manifest.programs[key.program]
        entry = programs.setdefault(key.program, {
            "stages": dict(sorted(prog.stages.items())),
            "axes": {a.name: {"values": list(a.values), "default": a.default} for a in prog.axes},
            "variants": {}})
        stages = {}
        for stage, unit in sorted(build.units.items()):
            blobs.setdefault(unit.text_hash, unit)
            stages[stage] = unit.text_hash
        entry["variants"].setdefault(variant_name(key), {})[target] = {
            "program": build.program_hash, "stages": stages}
    return programs, blobs


def write_bundle(builds: dict[tuple[VariantKey, str], VariantBuild], manifest: Manifest,
                 out_dir: str) -> dict:
    """Write the bundle; returns counts.  Files whose bytes are unchanged are not rewritten."""
    root = manifest.root
    programs, units = bundle_document(builds, manifest)
    doc = {"format": "shaderkit-bundle/1", "targets": sorted({t for _, t in builds}),
           "programs": programs}
    os.makedirs(os.path.join(out_dir, "blobs"), exist_ok=True)
    os.makedirs(os.path.join(out_dir, "origins"), exist_ok=True)
    written = 0
    for h, unit in units.items():
        origin = unit.to_origin_json(lambda p: os.path.relpath(p, root))
        written += _write_if_changed(os.path.join(out_dir, "blobs", h + ".glsl"), unit.text)
        written += _write_if_changed(os.path.join(out_dir, "origins", h + ".json"),
                                     json.dumps(origin, sort_keys=True, separators=(",", ":")) + "\n")
    # new blobs, then the manifest, then stale blobs: a static server never lists a missing blob
    written += _write_if_changed(os.path.join(out_dir, "manifest.json"),
                                 json.dumps(doc, sort_keys=True, indent=1) + "\n")
    for sub, suffix in (("blobs", ".glsl"), ("origins", ".json")):
        for name in os.listdir(os.path.join(out_dir, sub)):
            if name.endswith(suffix) and name[:-len(suffix)] not in units:
                os.remove(os.path.join(out_dir, sub, name))  # stale from an earlier build
    return {"variants": len(builds), "blobs": len(units), "files_written": written}


def _write_if_changed(path: str, text: str) -> int:
    data = text.encode("utf-8")
    try:
        with open(path, "rb") as fh:
            if fh.read() == data:
                return 0
    except FileNotFoundError:
        pass
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)
    return 1
