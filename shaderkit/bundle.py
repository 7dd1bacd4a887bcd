"""The bundle format, in one place: what ``shaderkit build`` writes, the server serves and the
reload clients read.

::

    manifest.json         {"format": FORMAT, "targets": [...], "programs": {name: {
                             "stages": {stage: file}, "axes": {axis: {"values", "default"}},
                             "variants": {"A=1,B=0": {target: {"program": program hash,
                                                              "stages": {stage: text hash}}}}}}}
                          (the server adds "revision", "epoch", "files" and "errors")
    blobs/<hash>.glsl     a flattened text; <hash> is the sha256 of its UTF-8 bytes
    origins/<hash>.json   its origin map (``Unit.to_origin_json``, paths relative to the root)

Every JSON file is written with sorted keys: the same input gives the same bytes.  The full
matrix (``build --variants all``) has its own format, ``shaderkit.matrix_bundle``: one residual
text per stage and a variant -> program table; ``read_manifest`` and ``read_bundle`` read both.
A bundle is written whole into a temporary folder beside ``out_dir`` and renamed over it
(``write_tree``): an interrupted build leaves the previous bundle as it was.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from .atomic_dir import write_tree
from .errors import ShaderkitError
from .origin import OriginMap
from .unit import Unit, declared_version
from .variants import VariantKey

FORMAT = "shaderkit-bundle/1"
MATRIX_FORMAT = "shaderkit-matrix-bundle/1"   # build --variants all: shaderkit.matrix_bundle
_DIGITS = 36                                   # a matrix variant code: one base-36 digit per axis
MANIFEST = "manifest.json"
BLOBS, ORIGINS = "blobs", "origins"

_AXIS = re.compile(r"[A-Za-z_]\w*\Z")        # the manifest's axis names are macro names
_VALUE = re.compile(r"(0|-?[1-9][0-9]*)\Z")  # as str(int) writes it: one spelling a value
_HASH = re.compile(r"[0-9a-f]{64}\Z")


class BundleError(ShaderkitError, ValueError):
    """A malformed part of a bundle: manifest, variant name, blob or origin map."""

    def __init__(self, message: str, where: str | None = None):
        super().__init__(f"{where}: {message}" if where else message)
        self.message = message
        self.where = where


# -- variant names: "A=1,B=0" ------------------------------------------------------------------
def variant_name(key: VariantKey | Mapping[str, int]) -> str:
    """The manifest's name of a variant: ``axis=value`` sorted by axis, ``,``-joined; "" for none."""
    pairs = sorted(key.items()) if isinstance(key, Mapping) else key.values
    for name, value in pairs:
        if not isinstance(name, str) or not _AXIS.match(name):
            raise BundleError(f"axis name {name!r} is not a macro name", "variant")
        if isinstance(value, bool) or not isinstance(value, int):
            raise BundleError(f"{name}: value {value!r} is not an integer", "variant")
    return ",".join(f"{k}={v}" for k, v in pairs)


def parse_variant_name(text: str) -> dict[str, int]:
    """``variant_name``'s inverse: {axis: value}; only the exact text it writes is accepted."""
    if not isinstance(text, str):
        raise BundleError(f"a variant name is a string, not {type(text).__name__}", "variant")
    out: dict[str, int] = {}
    if text == "":
        return out
    for part in text.split(","):
        name, eq, value = part.partition("=")
        where = f"variant {text!r}"
        if not eq:
            raise BundleError(f"{part!r} is not axis=value", where)
        if not _AXIS.match(name):
            raise BundleError(f"axis name {name!r} is not a macro name", where)
        if not _VALUE.match(value):
            raise BundleError(f"{name}: value {value!r} is not an integer as written by str(int)", where)
        if name in out:
            raise BundleError(f"axis {name} given twice", where)
        if out and name < next(reversed(out)):
            raise BundleError(f"axis {name} out of order (names are sorted)", where)
        out[name] = int(value)
    return out


def variant_key(program: str, text: str) -> VariantKey:
    return VariantKey.of(program, parse_variant_name(text))


# -- manifests ----------------------------------------------------------------------------------
def bundle_document(builds, manifest):
    """(programs part of manifest.json, {text hash: Unit}) of {(VariantKey, target): VariantBuild}.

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


def manifest_document(programs: Mapping, targets, **extra) -> dict:
    """The manifest of ``programs`` (``bundle_document``'s shape); ``extra``: the server's keys."""
    return {"format": FORMAT, "targets": list(targets), "programs": dict(programs), **extra}


def manifest_bytes(doc: Mapping) -> bytes:
    return (json.dumps(doc, sort_keys=True, indent=1) + "\n").encode("utf-8")


def read_manifest(data, where: str = MANIFEST) -> dict:
    """A manifest from its bytes (or parsed JSON), checked down to every variant name and hash."""
    if isinstance(data, (bytes, str)):
        try:
            data = json.loads(data)
        except ValueError as err:   # UnicodeDecodeError too
            raise BundleError(f"not JSON: {err}", where) from None
    if not isinstance(data, dict):
        raise BundleError("not a shaderkit bundle manifest (not a JSON object)", where)
    if data.get("format") not in (FORMAT, MATRIX_FORMAT):
        raise BundleError(f"not a shaderkit bundle manifest: format {data.get('format')!r}, "
                          f"expected {FORMAT!r} or {MATRIX_FORMAT!r}", where)
    programs = data.get("programs")
    if not isinstance(programs, dict):
        raise BundleError("'programs' is not an object", where)
    if not isinstance(data.get("targets", []), list):
        raise BundleError("'targets' is not a list", where)
    if data["format"] == MATRIX_FORMAT:
        return read_matrix_manifest(data, where)
    for name, entry in programs.items():
        at = f"{where}: programs.{name}"
        if not isinstance(entry, dict) or not isinstance(entry.get("variants"), dict):
            raise BundleError("has no 'variants' object", at)
        for variant, targets in entry["variants"].items():
            parse_variant_name(variant)
            if not isinstance(targets, dict):
                raise BundleError(f"variant {variant!r} is not an object of targets", at)
            for target, v in targets.items():
                stages = v.get("stages") if isinstance(v, dict) else None
                if not (isinstance(stages, dict) and stages and isinstance(v.get("program"), str)
                        and all(isinstance(h, str) and _HASH.match(h) for h in stages.values())):
                    raise BundleError(f"variant {variant!r} at {target}: expected {{\"program\": hash, "
                                      f"\"stages\": {{stage: 64 hex digits}}}}", at)
    return data


def read_matrix_manifest(data: dict, where: str) -> dict:
    """Check a parsed format-2 manifest down to every code, index and hash."""
    residuals = data.get("residuals")
    if not isinstance(residuals, dict):
        raise BundleError("'residuals' is not an object", where)
    for h, r in residuals.items():
        defines = r.get("defines") if isinstance(r, dict) else None
        if not (_HASH.match(h) and isinstance(defines, dict) and all(
                _AXIS.match(a) and isinstance(n, int) and not isinstance(n, bool) and n >= 1
                for a, n in defines.items())):
            raise BundleError(f"residual {h[:12]!r}: expected {{\"defines\": {{axis: line}}}}", where)
    for name, entry in data["programs"].items():
        at = f"{where}: programs.{name}"
        if not isinstance(entry, dict) or not isinstance(entry.get("targets"), dict):
            raise BundleError("has no 'targets' object", at)
        axes, order = entry.get("axes"), entry.get("order")
        if not (isinstance(axes, dict) and isinstance(order, list) and order == sorted(axes)
                and all(isinstance(a.get("values"), list) for a in axes.values())):
            raise BundleError("'order' is not its sorted 'axes' names", at)
        wide = any(len(a["values"]) > _DIGITS for a in axes.values())
        for target, t in entry["targets"].items():
            where_t = f"{at} at {target}"
            if not isinstance(t, dict) or not all(isinstance(t.get(k), (dict, list)) for k in
                                                   ("stages", "programs", "variants")):
                raise BundleError("expected 'stages', 'programs' and 'variants'", where_t)
            if not all(isinstance(h, str) and h in residuals for h in t["stages"].values()) or not t["stages"]:
                raise BundleError("a stage names no residual of 'residuals'", where_t)
            if not all(isinstance(h, str) and _HASH.match(h) for h in t["programs"]):
                raise BundleError("'programs' is not a list of 64-hex-digit hashes", where_t)
            count = len(t["programs"])
            for code, index in t["variants"].items():
                digits = code.split(".") if wide else list(code)
                if len(digits) != len(order) or not (isinstance(index, int) and 0 <= index < count):
                    raise BundleError(f"variant code {code!r}: bad code or program index", where_t)
    return data


def variants(doc: Mapping, target: str):
    """(program, variant name, {"program": hash, "stages": {stage: text hash}}) at ``target``."""
    if doc.get("format") != FORMAT:
        raise BundleError("a matrix bundle lists no texts per variant (matrix_bundle.matrix_variant)")
    for name, entry in sorted(doc.get("programs", {}).items()):
        for variant, targets in sorted(entry["variants"].items()):
            if target in targets:
                yield name, variant, targets[target]


def program_targets(entry: Mapping) -> dict[str, int]:
    """{target: number of variants} of one program entry, in either format."""
    if "targets" in entry and "variants" not in entry:      # a matrix bundle's entry
        return {t: len(v["variants"]) for t, v in sorted(entry["targets"].items())}
    counts: dict[str, int] = {}
    for per_target in entry.get("variants", {}).values():
        for t in per_target:
            counts[t] = counts.get(t, 0) + 1
    return dict(sorted(counts.items()))


def variant_entry(entry: Mapping, variant: str, target: str) -> dict | None:
    """{"program": hash, "stages": {stage: text hash}} of a named variant at ``target``, in
    either format (a matrix entry's texts are residuals: ``matrix_bundle.variant_text``);
    None when the entry has no such variant there."""
    if "targets" in entry and "variants" not in entry:
        at = entry["targets"].get(target)
        if at is None:
            return None
        try:
            values = parse_variant_name(variant)
        except BundleError:
            return None
        axes, order = entry["axes"], entry["order"]
        if sorted(values) != order or any(values[a] not in axes[a]["values"] for a in order):
            return None
        return matrix_row(at, variant_code(order, axes, values))
    return entry.get("variants", {}).get(variant, {}).get(target)


def matrix_row(at: Mapping, code: str) -> dict | None:
    """{"program": hash, "stages": {stage: residual hash}} of ``code`` in a matrix entry's
    table at one target (``entry["targets"][target]``), None when it lists no such variant."""
    index = at["variants"].get(code)
    return None if index is None else {"program": at["programs"][index], "stages": dict(at["stages"])}


def variant_names(entry: Mapping, target: str) -> list[str]:
    """The names of the variants a program entry lists at ``target``, in either format, sorted."""
    if "targets" in entry and "variants" not in entry:
        at = entry["targets"].get(target)
        return sorted(variant_name(variant_values(entry, code)) for code in (at["variants"] if at else ()))
    return sorted(v for v, per in entry.get("variants", {}).items() if target in per)


def variant_values(entry: Mapping, code: str) -> dict[str, int]:
    """``variant_code``'s inverse: the axis values of a matrix entry's variant code."""
    axes, order = entry["axes"], entry["order"]
    if any(len(axes[a]["values"]) > _DIGITS for a in order):
        digits = [int(d) for d in code.split(".")]
    else:
        digits = [int(d, _DIGITS) for d in code]
    return {a: axes[a]["values"][i] for a, i in zip(order, digits)}


def variant_code(order, axes: Mapping, values: Mapping) -> str:
    """A matrix bundle's code of ``values`` (axis -> value); ``axes``: the entry's "axes"
    object (the rule: ``shaderkit.matrix_bundle``'s docstring)."""
    try:
        indices = [list(axes[a]["values"]).index(values[a]) for a in order]
    except (KeyError, ValueError):
        raise BundleError(f"no variant {dict(values)} of axes {list(order)}", "variant") from None
    if all(len(axes[a]["values"]) <= _DIGITS for a in order):
        return "".join("0123456789abcdefghijklmnopqrstuvwxyz"[i] for i in indices)
    return ".".join(map(str, indices))


def text_hashes(doc: Mapping, targets=None) -> set[str]:
    """Every text hash the manifest names (at ``targets`` only, when given)."""
    out = set()
    if doc.get("format") != FORMAT:   # a matrix bundle: its residuals
        for entry in doc.get("programs", {}).values():
            for target, t in entry.get("targets", {}).items():
                if targets is None or target in targets:
                    out.update(t["stages"].values())
        return out
    for entry in doc.get("programs", {}).values():
        for per_target in entry.get("variants", {}).values():
            for target, v in per_target.items():
                if targets is None or target in targets:
                    out.update(v["stages"].values())
    return out


# -- blobs and origin maps ----------------------------------------------------------------------
def blob_path(digest: str) -> str:
    return f"{BLOBS}/{digest}.glsl"


def origin_path(digest: str) -> str:
    return f"{ORIGINS}/{digest}.json"


def blob_hash(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def read_blob(digest: str, data: bytes) -> str:
    """The text of blob ``digest`` from its bytes; a torn or foreign file is refused."""
    if hashlib.sha256(data).hexdigest() != digest:
        raise BundleError("does not hash to its name (torn or corrupt)", f"blob {digest[:12]}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise BundleError(f"not UTF-8 text: {err}", f"blob {digest[:12]}") from None


def origin_bytes(obj: Mapping) -> bytes:
    return (json.dumps(obj, sort_keys=True, separators=(",", ":")) + "\n").encode("utf-8")


def read_origin(data, where: str = "origin map", text: str | None = None) -> dict:
    """An origin map from its bytes (or parsed JSON), its shape checked (and that it fits
    ``text``, when given)."""
    if isinstance(data, (bytes, str)):
        try:
            data = json.loads(data)
        except ValueError as err:
            raise BundleError(f"not JSON: {err}", where) from None
    if not isinstance(data, dict):
        raise BundleError("not a JSON object", where)
    if data.get("version") != 1:
        raise BundleError(f"unknown origin map version {data.get('version')!r} (expected 1)", where)
    files, instances, runs = data.get("files"), data.get("instances"), data.get("runs")
    if not (isinstance(files, list) and all(isinstance(f, str) for f in files)):
        raise BundleError("'files' is not a list of paths", where)
    if not isinstance(instances, list) or not all(
            _ints(i, 3, nullable=1) and 0 <= i[0] < len(files) and (i[1] is None or 0 <= i[1] < k)
            for k, i in enumerate(instances)):
        raise BundleError("'instances' is not a list of [file index, parent, line]", where)
    out_line = 1
    for r in runs if isinstance(runs, list) else [None]:
        if not (isinstance(r, list) and len(r) == 6 and _ints(r[:5], 5)
                and (r[5] is None or isinstance(r[5], str))):
            raise BundleError("'runs' is not a list of [out, count, instance, src, column, injected]",
                              where)
        if r[0] != out_line or r[1] < 0 or not -1 <= r[2] < len(instances) or (r[5] is None and r[2] < 0):
            raise BundleError(f"run {r} does not continue at output line {out_line}", where)
        out_line += r[1]
    if data.get("lines") != out_line - 1:
        raise BundleError(f"'lines' is {data.get('lines')!r}, its runs cover {out_line - 1}", where)
    if not isinstance(data.get("defines", {}), dict) or not isinstance(data.get("target"), (str, type(None))):
        raise BundleError("'defines' is not an object or 'target' not a string", where)
    if text is not None:
        n = text.count("\n") + (not text.endswith("\n"))
        if data["lines"] != n and not (data["lines"] == 0 and text == "\n"):   # "\n": an empty file
            raise BundleError(f"maps {data['lines']} lines, its text has {n}", where)
    return data


def _ints(seq, n: int, nullable: int | None = None) -> bool:
    return isinstance(seq, list) and len(seq) == n and all(
        (k == nullable and v is None) or (isinstance(v, int) and not isinstance(v, bool))
        for k, v in enumerate(seq))


def unit_from_blob(text: str, origin, where: str = "origin map") -> Unit:
    """The ``Unit`` of a served text: same hashes and ``locate`` as the one it was written from.

    ``origin``: the origin map (bytes or parsed JSON); None: lines map to the text itself.
    """
    if origin is None:
        omap = OriginMap()
        omap.add_instance("<revision text>", None, 0)
        omap.add_source(0, 1, text.count("\n") + (not text.endswith("\n")))
        version, es = declared_version(text) or (None, None)
        return Unit(text, omap, "<revision text>", None, version, es, {}, {}, frozenset())
    return Unit.from_origin_json(text, read_origin(origin, where, text))


# -- a bundle on disk ---------------------------------------------------------------------------
def write_bundle(builds, manifest, out_dir: str) -> dict:
    """Write the bundle of ``builds`` (whole: ``write_tree``); returns counts."""
    root = manifest.root
    programs, units = bundle_document(builds, manifest)
    doc = manifest_document(programs, sorted({t for _, t in builds}))
    files = {MANIFEST: manifest_bytes(doc)}
    for h, unit in units.items():
        files[blob_path(h)] = unit.text.encode("utf-8")
        files[origin_path(h)] = origin_bytes(unit.to_origin_json(lambda p: os.path.relpath(p, root)))
    written = write_tree(out_dir, files)
    return {"variants": len(builds), "blobs": len(units), "files_written": written}


@dataclass
class Bundle:
    """A bundle read back: the manifest, every text it names and their origin maps."""

    manifest: dict
    texts: dict[str, str]
    origins: dict[str, dict]
    _units: dict = field(default_factory=dict, repr=False)

    def unit(self, digest: str) -> Unit:
        if digest not in self._units:
            self._units[digest] = unit_from_blob(self.texts[digest], self.origins.get(digest),
                                                 origin_path(digest))
        return self._units[digest]


def read_bundle(out_dir: str) -> Bundle:
    """Read a written bundle, every blob checked against its hash; a missing origin map is
    allowed (lines then map to the text), a missing blob is not."""
    def read(rel: str) -> bytes | None:
        try:
            with open(os.path.join(out_dir, rel), "rb") as fh:
                return fh.read()
        except FileNotFoundError:
            return None

    data = read(MANIFEST)
    if data is None:
        raise BundleError("no manifest.json", out_dir)
    doc = read_manifest(data, os.path.join(out_dir, MANIFEST))
    texts, origins = {}, {}
    for h in sorted(text_hashes(doc)):
        blob = read(blob_path(h))
        if blob is None:
            raise BundleError(f"the manifest names {blob_path(h)}, which is missing", out_dir)
        texts[h] = read_blob(h, blob)
        raw = read(origin_path(h))
        if raw is not None:
            origins[h] = read_origin(raw, origin_path(h))
    return Bundle(doc, texts, origins)
