"""Bundles and incremental rebuilds of a program manifest.

A bundle (``shaderkit.bundle`` owns its format) is reproducible: same input, same bytes::

    dist/manifest.json            program -> variant -> target -> stage -> text hash
    dist/blobs/<hash>.glsl        flattened texts, one per exact text (deduplicated)
    dist/origins/<hash>.json      their origin maps, paths relative to the shader root

``build_bundle`` writes ``--variants all`` in the matrix format instead (``shaderkit.matrix_bundle``:
one residual text per stage file and a variant -> program table, from one preprocess per stage).

``IncrementalBuilder`` keeps the resolved state and, after an edit, re-resolves only the
stage texts whose files (or include look-ups) the edit touches, and reports which programs
must be recompiled: those whose canonical text changed.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field

from .bundle import bundle_document, variant_name, write_bundle  # noqa: F401 -- their old home
from .errors import ShaderkitError, UsageError
from .preprocess import Preprocessor
from .programs import Manifest, load_manifest
from .splice import code_only_edit
from .variants import VariantBuild, VariantKey, VariantResolver


SELECTION_WORDS = ("used", "all", "defaults")


@dataclass(frozen=True)
class SetSelection:
    """``--variants SET[,SET]``: what these variant sets (and the toggles) reach."""

    names: tuple[str, ...]


def parse_selection(text: str):
    """``used`` (the declared sets' reach), ``all``, ``defaults``, a JSON request FILE, or SET[,SET]."""
    if text in SELECTION_WORDS:
        return text
    if text.endswith(".json") or os.path.sep in text or os.path.isfile(text):
        return load_variant_requests(text)
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UsageError(f"--variants {text!r}: expected used, all, defaults, SET[,SET] or a JSON file")
    return SetSelection(names)


def select_keys(resolver: VariantResolver, program, which) -> list[VariantKey]:
    """'used', 'all', 'defaults', a SetSelection, or a list of {program, defines} requests."""
    if which == "used":
        return resolver.reachable_keys(program)
    if which == "all":
        return resolver.all_keys(program)
    if which == "defaults":
        return [resolver.key(program)]
    if isinstance(which, SetSelection):
        return resolver.reachable_keys(program, resolver.manifest.scenes.select(which.names))
    keys = [resolver.key(program, r.get("defines", {})) for r in which if r.get("program") == program.name]
    return sorted(set(keys))


def build_bundle(manifest_path: str, which="used", targets=None, out_dir: str = "dist",
                 format: str = "matrix") -> dict:
    """``shaderkit build``: resolve the selection and write its bundle; returns counts.

    ``format`` "matrix" (the default) writes the matrix format (``shaderkit.matrix_bundle``):
    one residual per stage and target and a table of the selected variants (``all``: the full
    matrix), from one preprocess per stage file; "texts" resolves the selection key by key into
    format 1, every variant's flattened texts (so does a matrix build whose stage has no
    residual, with a note).  Either is written whole to a temporary folder renamed over
    ``out_dir``.
    """
    from .matrix import Matrix
    from .matrix_bundle import ResidualUnavailable, matrix_document, write_matrix_bundle
    from .progress import Progress

    if format not in ("matrix", "texts"):
        raise UsageError(f"--format {format!r}: want matrix or texts")
    if format == "texts":
        return _build_texts(manifest_path, which, targets, out_dir)
    manifest = load_manifest(manifest_path)
    targets = tuple(sorted(targets or manifest.targets))
    resolver = VariantResolver(manifest)
    matrix = Matrix(resolver)
    if which == "all":
        selection = None
        total = sum(manifest.scenes.count_valid(list(p.axes)) for p in manifest.programs.values())
    else:
        selection = {p.name: [k.defines for k in select_keys(resolver, p, which)]
                     for p in manifest.programs.values()}
        total = sum(map(len, selection.values()))
        if total == 0:   # an empty bundle is an error, not a success
            raise UsageError(f"--variants {which if isinstance(which, str) else 'FILE'}: the selection "
                             f"reaches no variant of {manifest_path}")
    label = "build --variants all" if which == "all" else "build"
    try:
        with Progress(total * len(targets), label, "variant") as bar:
            doc, units = matrix_document(matrix, targets, bar.update, selection)
            counts = write_matrix_bundle(doc, units, manifest.root, out_dir)
            bar.summary = (f"wrote {out_dir}: {counts['variants']} variant(s), {counts['programs']} program(s), "
                           f"{counts['blobs']} residual text(s), {counts['bytes'] / 1e3:,.0f} kB, "
                           f"{counts['files_written']} file(s) changed in {bar.seconds:.1f} s")
    except ResidualUnavailable as err:
        if selection is None:
            raise
        print(f"shaderkit: {err}: writing every variant's texts (--format texts)", file=sys.stderr)
        return _build_texts(manifest_path, which, targets, out_dir)
    counts["warnings"] = list(manifest.scenes.warnings)
    return counts


def _build_texts(manifest_path: str, which, targets, out_dir: str) -> dict:
    """Format 1: every selected variant's flattened texts, resolved key by key."""
    from .progress import Progress

    builder = IncrementalBuilder(manifest_path, variants=which, targets=targets)
    total = len(builder.targets) * sum(len(select_keys(builder.resolver, p, which))
                                       for p in builder.manifest.programs.values())
    if total == 0:   # an empty bundle is an error, not a success
        raise UsageError(f"--variants {which if isinstance(which, str) else 'FILE'}: the selection "
                         f"reaches no variant of {manifest_path}")
    with Progress(total, "build", "variant") as bar:
        builds = builder.build(bar.update)
        counts = write_bundle(builds, builder.manifest, out_dir)
        counts["programs"] = len({(t, b.program_hash) for (_, t), b in builds.items()})
        bar.summary = (f"wrote {out_dir}: {counts['variants']} variant(s), {counts['programs']} "
                       f"program(s), {counts['blobs']} unique text(s), {counts['files_written']} "
                       f"file(s) changed in {bar.seconds:.1f} s")
    counts["warnings"] = list(builder.manifest.scenes.warnings)
    return counts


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
    def __init__(self, manifest_path: str, variants="used", targets=None):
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

    def build(self, tick=None) -> dict[tuple[VariantKey, str], VariantBuild]:
        """Resolve every selected key at every target; ``tick(n)``: progress, n variants done."""
        self.builds = {}
        self.users: dict[int, set] = {}   # id(unit) -> the variants built from it
        for program in self.manifest.programs.values():
            for key in select_keys(self.resolver, program, self.which):
                for target in self.targets:
                    self._put((key, target), self.resolver.resolve(key, target))
                if tick is not None:
                    tick(len(self.targets))
        return self.builds

    def _put(self, ident, build: VariantBuild) -> None:
        self.builds[ident] = build
        for unit in build.units.values():
            self.users.setdefault(id(unit), set()).add(ident)

    def rebuild(self, changed_paths) -> RebuildReport:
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
        old_scans = {}
        for path in changed:
            old_scan = self.pp.cache.invalidate(path)
            if old_scan is not None and path != self.manifest_path and self._code_only_edit(old_scan, path):
                old_scans[path] = old_scan
        report.reasons.update(self.resolver.invalidate_files(
            {p for p in changed if p != self.manifest_path}, keep_axis_scans=set(old_scans),
            old_scans=old_scans))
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
        try:
            new_scan = self.pp.cache.get(path)
        except ShaderkitError:
            return False
        return code_only_edit(old_scan, new_scan, self.manifest.axes)