"""Building a revision from a ``Snapshot``: manifest + every variant's stage texts, in memory.

The preprocessor reads through a ``MemoryLoader`` over the snapshot, never the disk, so a
file saved during the build cannot tear it.  One ``SnapshotBuilder`` lives as long as the
server and is used from one worker thread only: its scan cache and variant memos stay warm,
and only what the changed files touch is preprocessed again.

A failed build raises nothing: ``BuildResult.errors`` holds mapped diagnostics (file:line of
the offending directive, include chain, source line) and ``programs`` is None.
"""

from __future__ import annotations

import os
import re
import time
import tomllib
from dataclasses import dataclass, field

from shaderkit.build import select_keys
from shaderkit.bundle import bundle_document, variant_name
from shaderkit.matrix import Matrix
from shaderkit.matrix_bundle import ResidualUnavailable, matrix_document
from shaderkit.errors import IncludeNotFoundError, ShaderkitError, ShaderSourceError, Site
from shaderkit.preprocess import Preprocessor
from shaderkit.programs import Manifest, ManifestError, parse_manifest
from shaderkit.source import MemoryLoader, SourceCache
from shaderkit.splice import code_only_edit
from shaderkit.unit import Unit
from shaderkit.variants import VariantBuild, VariantResolver, program_hash

from .snapshot import Snapshot


@dataclass
class BuildResult:
    snapshot: Snapshot
    programs: dict | None                 # bundle shape (see shaderkit.bundle)
    targets: list[str] = field(default_factory=list)
    blobs: dict[str, Unit] = field(default_factory=dict)   # text hash -> unit
    errors: list[dict] = field(default_factory=list)
    has_manifest: bool = True
    seconds: float = 0.0
    residuals: dict | None = None         # variants "all": the matrix bundle's "residuals"

    @property
    def ok(self) -> bool:
        return self.programs is not None and not self.errors


class SnapshotBuilder:
    def __init__(self, manifest_rel: str = "programs.toml", variants="used",
                 max_errors: int = 20, max_file_bytes: int = 4 * 1024 * 1024, format: str = "matrix"):
        self.manifest_rel = manifest_rel
        self.variants = variants
        self.format = format                # "matrix" (residuals + a variant table) or "texts"
        self.max_errors = max_errors
        self.cache = SourceCache(MemoryLoader({}), max_file_bytes=max_file_bytes)
        self.resolver: VariantResolver | None = None
        self.clean: dict[int, Unit] = {}    # texts without a live #error (the unit kept: ids stay unique)
        self.last: Snapshot | None = None     # the snapshot the memos are valid for
        self.keys: dict[str, list] = {}       # program -> its selected keys, for keys_source
        self.keys_source: bytes | None = None
        self.matrix: Matrix | None = None     # format "matrix": the residuals and key tables
        self.matrix_source: bytes | None = None   # the programs.toml the matrix was made for

    def build(self, snap: Snapshot) -> BuildResult:
        start = time.perf_counter()
        result = self._build(snap)
        result.seconds = time.perf_counter() - start
        return result

    def _build(self, snap: Snapshot) -> BuildResult:
        changed = snap.changed_paths(self.last)
        if changed:
            self.clean = {k: u for k, u in self.clean.items() if not changed & u.files.keys()}
        self.cache.set_loader(MemoryLoader(snap.absolute()))
        old_scans = {path: self.cache.invalidate(path) for path in changed}
        edits = {}
        if self.resolver is not None:
            # code-only edits keep the variant trees and splice the new lines into each text
            axes = self.resolver.manifest.axes
            for path, old in old_scans.items():
                try:
                    if old is not None and code_only_edit(old, self.cache.get(path), axes):
                        edits[path] = old
                except ShaderkitError:
                    pass        # unreadable now: the build reports it
            self.resolver.invalidate_files(changed, keep_axis_scans=set(edits), old_scans=edits)
        self.last = snap
        manifest_path = os.path.join(snap.root, self.manifest_rel)
        if self.manifest_rel not in snap.files:
            return BuildResult(snap, {}, has_manifest=False)
        try:
            manifest = self._manifest(snap, manifest_path)
        except ShaderkitError as err:
            return BuildResult(snap, None, errors=[error_dict(err, snap)])
        if self.resolver is None:
            self.resolver = VariantResolver(manifest, Preprocessor([snap.root], cache=self.cache))
        self.resolver.manifest = manifest   # memos are keyed by file and values, not program
        if self.format == "matrix" and self.variants == "all":
            return self._build_matrix(snap, manifest, changed, None)
        selection, errors = self._selection(snap, manifest)
        if self.format == "matrix" and not errors:
            result = self._build_matrix(snap, manifest, changed, {
                name: [k.defines for k in keys] for name, keys in selection.items()})
            if result is not None:
                return result
            # a stage that has no residual: this revision key by key (its errors mapped, or
            # its texts served)
        builds, seen = {}, set()
        for program in manifest.programs.values():
            keys = selection.get(program.name)
            if keys is None:
                continue
            for target in sorted(manifest.targets):
                for key in keys:
                    try:
                        builds[(key, target)] = self._resolve(program, key, target, errors, seen, snap)
                    except _Failed:
                        break   # the first error per program and target is enough to act on
                if len(errors) >= self.max_errors:
                    break
        if errors:
            return BuildResult(snap, None, errors=errors)
        programs, blobs = bundle_document(builds, manifest)
        return BuildResult(snap, programs, sorted(manifest.targets), blobs)

    def _selection(self, snap: Snapshot, manifest: Manifest) -> tuple[dict, list]:
        """({program: its selected VariantKeys}, errors), kept while programs.toml is unchanged."""
        source = snap.files[self.manifest_rel]
        if self.keys_source != source:      # the selection's keys: the manifest decides them
            self.keys, self.keys_source = {}, source
        errors = []
        for program in manifest.programs.values():
            if program.name not in self.keys:
                try:
                    self.keys[program.name] = select_keys(
                        self.resolver, program,
                        list(self.variants) if isinstance(self.variants, tuple) else self.variants)
                except ShaderkitError as err:   # a requested variant the manifest does not allow
                    errors.append(error_dict(err, snap, program=program.name))
        return {n: k for n, k in self.keys.items() if n in manifest.programs}, errors

    def _build_matrix(self, snap: Snapshot, manifest: Manifest, changed: set, selection) -> BuildResult | None:
        """The matrix bundle's manifest (one residual per stage and target, a variant table of
        the selection, or of the full matrix when None), kept across edits: an edit that leaves
        the walks alike (code only, a #define nothing tests) re-hashes texts, walks no key.
        None when a stage of a selection has no residual (the caller goes key by key)."""
        text = snap.files[self.manifest_rel]
        if self.matrix is None or self.matrix_source != text:
            self.matrix, self.matrix_source = Matrix(self.resolver), text
        else:
            self.matrix.invalidate(changed)
        try:
            doc, units = matrix_document(self.matrix, sorted(manifest.targets), selection=selection)
        except ResidualUnavailable as err:
            if selection is not None:
                return None        # the caller resolves the selection key by key
            cause = err.cause if isinstance(err.cause, ShaderSourceError) else err
            return BuildResult(snap, None, errors=[error_dict(cause, snap)])
        except ShaderkitError as err:
            return BuildResult(snap, None, errors=[error_dict(err, snap)])
        errors = matrix_error_directives(self.matrix, doc, snap, self.max_errors, selection)
        if errors:
            return BuildResult(snap, None, errors=errors)
        return BuildResult(snap, doc["programs"], list(doc["targets"]), units,
                           residuals=doc["residuals"])

    def _manifest(self, snap: Snapshot, path: str) -> Manifest:
        try:
            text = snap.files[self.manifest_rel].decode("utf-8")
            data = tomllib.loads(text)
        except UnicodeDecodeError:
            raise ManifestError("not valid UTF-8", Site(path, 1)) from None
        except tomllib.TOMLDecodeError as err:
            m = re.search(r"\(at line (\d+), column (\d+)\)", str(err))
            msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(err))
            site = Site(path, int(m[1]), int(m[2])) if m else Site(path, 1)
            raise ManifestError(f"malformed TOML: {msg}", site) from None
        manifest = parse_manifest(data, path, text)
        for program in manifest.programs.values():
            for stage, rel in program.stages.items():
                # parse_manifest looked at the disk; the build must agree with the snapshot
                if os.path.normpath(rel).replace(os.sep, "/") not in snap.files:
                    raise ManifestError(f"programs.{program.name}.{stage}: no such stage file {rel}",
                                        Site(path, 1))
        return manifest

    def _resolve(self, program, key, target, errors, seen, snap) -> VariantBuild:
        units = {}
        for stage in program.stages:
            try:
                unit = units[stage] = self.resolver.stage_unit(program, stage, target, key)
                # texts are shared by many variants: look for #error once per text
                d = None if id(unit) in self.clean else error_directive(
                    unit, snap, program=program.name, variant=variant_name(key), target=target, stage=stage)
                if d is None:
                    self.clean[id(unit)] = unit
            except ShaderkitError as err:
                d = error_dict(err, snap, program=program.name, variant=variant_name(key),
                               target=target, stage=stage)
            if d is not None:
                if (d["location"], d["message"]) not in seen:
                    seen.add((d["location"], d["message"]))
                    errors.append(d)
                raise _Failed from None
        return VariantBuild(key, target, units, program_hash(units))


class _Failed(Exception):
    pass


def matrix_error_directives(matrix: Matrix, doc: dict, snap: Snapshot, limit: int,
                            selection=None) -> list[dict]:
    """A ``#error`` some variant of the matrix keeps: a build error at the directive, naming
    the first such variant (residuals without an ``#error`` line cost nothing here)."""
    errors, seen = [], set()
    for name, entry in doc["programs"].items():
        program = matrix.manifest.programs[name]
        for target in entry["targets"]:
            for stage in sorted(program.stages):
                part = matrix.stage(program, stage, target)
                res = part.residual
                if res is None or not any(res.piece_errors):
                    continue
                for values in matrix.keys(program) if selection is None else selection[name]:
                    lines = res.error_lines(res.text_id(values))
                    if not lines:
                        continue
                    d = error_directive(part.unit, snap, at_line=lines[0], program=name,
                                        variant=variant_name(values), target=target, stage=stage)
                    if d is not None and (d["location"], d["message"]) not in seen:
                        seen.add((d["location"], d["message"]))
                        errors.append(d)
                    break
                if len(errors) >= limit:
                    return errors
    return errors


_ERROR_DIRECTIVE = re.compile(r"^[ \t]*#[ \t]*error\b[ \t]*(.*)$", re.M)


def _error_line_start(text: str) -> int:
    """Where the first ``#error`` line starts, or -1: ``str.find`` over the few "error"s of a
    text is many times faster than the multi-line regex over all of it (texts are ~30 KB)."""
    i = text.find("error")
    while i >= 0:
        start = text.rfind("\n", 0, i) + 1
        if text[start:i].strip(" \t") == "#" and not (text[i + 5:i + 6].isalnum() or text[i + 5:i + 6] == "_"):
            return start
        i = text.find("error", i + 5)
    return -1


def error_directive(unit: Unit, snap: Snapshot, at_line: int | None = None, **context) -> dict | None:
    """A ``#error`` the preprocessor kept (it keeps live branches only): every driver
    rejects the stage, so it is a build error at the directive, not a good revision.
    ``at_line``: the text's line of the directive (a residual keeps dead ones too)."""
    if at_line is None:
        start = _error_line_start(unit.text)
        m = None if start < 0 else _ERROR_DIRECTIVE.match(unit.text, start)
        if m is None:
            return None
        out_line = unit.text.count("\n", 0, m.start()) + 1
    else:
        out_line = at_line
        m = _ERROR_DIRECTIVE.match(unit.text.split("\n")[at_line - 1])
        if m is None:
            return None
    origin = unit.origin(out_line)
    path = rel_path(origin.path, snap.root) if origin is not None and origin.path else None
    line = origin.line if origin is not None and origin.path else None
    text = m[1].strip()
    return diagnostic_dict(
        severity="error", message=f"#error {text}" if text else "#error", path=path, line=line,
        column=None, included_from=[(rel_path(p, snap.root), n) for p, n in
                                    (origin.included_from if origin is not None else ())],
        source_text=source_line(snap, path, line), kind="ErrorDirective", **context)


def rel_path(path: str | None, root: str) -> str | None:
    if path is None:
        return None
    if path == root or path.startswith(root + os.sep):
        return os.path.relpath(path, root).replace(os.sep, "/")
    return os.path.basename(path)   # never leak absolute paths outside the root


def source_line(snap: Snapshot, rel: str | None, line: int | None) -> str | None:
    data = snap.files.get(rel) if rel else None
    if data is None or not line:
        return None
    lines = data.decode("utf-8", "replace").splitlines()
    return lines[line - 1] if 1 <= line <= len(lines) else None


def error_dict(err: Exception, snap: Snapshot, **context) -> dict:
    """A build error as a diagnostic dict (same keys as the client diagnostics)."""
    site = getattr(err, "site", None) if isinstance(err, ShaderSourceError) else None
    message = err.message if isinstance(err, ShaderSourceError) else str(err)
    message = message.replace(snap.root + os.sep, "").replace(snap.root, ".")   # root-relative
    if isinstance(err, IncludeNotFoundError):   # say why a file that exists was not found
        for probe in getattr(err, "searched", ()):
            why = snap.left_out.get(rel_path(probe, snap.root) or "")
            if why is not None and (probe == snap.root or probe.startswith(snap.root + os.sep)):
                message += f"; {rel_path(probe, snap.root)} exists but is not served: {why}"
                break
    rel = rel_path(site.path, snap.root) if site else None
    return diagnostic_dict(
        severity="error", message=message, path=rel, line=site.line if site else None,
        column=site.column if site else None,
        included_from=[(rel_path(s.path, snap.root), s.line)
                       for s in getattr(err, "included_from", ())],
        source_text=source_line(snap, rel, site.line if site else None),
        kind=type(err).__name__, **context)


def diagnostic_dict(*, severity: str, message: str, path: str | None, line: int | None,
                    column: int | None, included_from, source_text: str | None, **extra) -> dict:
    location = None
    if path is not None:
        location = f"{path}:{line}" + (f":{column}" if column else "") if line else path
    return {"severity": severity, "message": message, "location": location, "path": path,
            "line": line, "column": column,
            "included_from": [{"path": p, "line": n} for p, n in included_from],
            "source_text": source_text, **extra}


def render_diagnostic(d: dict) -> str:
    """Compiler style: ``path:line:col: error: message``, the source line, a caret, the chain."""
    head = f"{d['location']}: " if d.get("location") else (
        f"<{d['injected']}>: " if d.get("injected") else "")
    out = [f"{head}{d['severity']}: {d['message']}"]
    if d.get("source_text") is not None:
        out.append("    " + d["source_text"])
        if d.get("column"):
            pad = "".join(c if c == "\t" else " " for c in d["source_text"][:d["column"] - 1])
            out.append("    " + pad + "^")
    out.extend(f"    included from {i['path']}:{i['line']}" for i in d.get("included_from", ()))
    return "\n".join(out)
