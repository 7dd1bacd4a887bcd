"""The matrix bundle (``build --variants all``): one residual text per stage, a variant table.

::

    manifest.json   {"format": MATRIX_FORMAT, "targets": [...], "programs": {name: {
                       "stages": {stage: file}, "axes": {axis: {"values", "default"}},
                       "order": [axis, ...],                 # a variant code's axes (sorted)
                       "targets": {target: {"stages": {stage: residual hash},
                                            "programs": [program hash, ...],   # sorted
                                            "variants": {code: index into "programs"}}}}},
                     "residuals": {hash: {"defines": {axis: line}}}}
    blobs/<hash>.glsl, origins/<hash>.json   the residual texts and their origin maps

A residual is its stage preprocessed once with the axes it sees left to the driver
(``shaderkit.residual``): it starts with one ``#define AXIS value`` line per such axis, at the
lines "defines" names.  A client compiles a variant's stage from its residual with those lines
set to the variant's values (``variant_text``); no line moves, so the one origin map maps the
driver's errors for every variant.  The table lists the full matrix (constraints applied);
variants with one program hash compile to one program (equal canonical texts).

A variant's code: for each axis of "order", the index of its value in the axis's "values",
one base-36 digit each (``0``-``9``, ``a``-``z``); where an axis has more than 36 values,
the indices in decimal joined by ``.``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from .atomic_dir import write_tree
from .bundle import (MANIFEST, MATRIX_FORMAT, BundleError, blob_path, manifest_bytes, origin_bytes,
                     matrix_row, origin_path, variant_code)
from .errors import ShaderkitError

def variant_text(text: str, defines: Mapping, values: Mapping) -> str:
    """The residual ``text`` with each of its define lines set to ``values``: what a driver gets."""
    lines = text.split("\n")
    for axis, line in defines.items():
        lines[line - 1] = f"#define {axis} {values[axis]}"
    return "\n".join(lines)


def matrix_variant(doc: Mapping, program: str, target: str, values: Mapping) -> tuple[str, dict]:
    """(program hash, {stage: residual hash}) of a variant of ``program`` at ``target``."""
    entry = doc["programs"][program]
    row = matrix_row(entry["targets"][target], variant_code(entry["order"], entry["axes"], values))
    if row is None:
        raise BundleError(f"{program}: {dict(values)} is not a variant (constraints)", "variant")
    return row["program"], row["stages"]


# -- writing ------------------------------------------------------------------------------------
class ResidualUnavailable(ShaderkitError):
    """A stage whose residual could not be made; ``cause``: what its preprocess raised (a
    missing include is one for every variant too; an undefined macro under an undecided
    ``#if`` in GLSL ES only for the residual)."""

    def __init__(self, message: str, cause: Exception | None):
        super().__init__(message)
        self.cause = cause


def matrix_document(matrix, targets, tick=None, selection=None) -> tuple[dict, dict]:
    """(manifest.json, {hash: residual Unit}) of every program's full matrix at ``targets``;
    ``selection`` (program -> [values, ...]): a table of those keys only (``serve``'s sets)."""
    manifest = matrix.manifest
    programs, residuals, units = {}, {}, {}
    for name in sorted(manifest.programs):
        prog = manifest.programs[name]
        axes = {a.name: {"values": list(a.values), "default": a.default} for a in prog.axes}
        order = sorted(axes)
        keys = matrix.keys(prog) if selection is None else selection.get(name, [])
        if not keys:
            continue
        codes = matrix.codes(prog, order, axes, keys)
        per_target = {}
        for target in targets:
            stages = {}
            for stage in sorted(prog.stages):
                part = matrix.stage(prog, stage, target)
                if part.unit is None:
                    raise ResidualUnavailable(f"{name}.{stage} at {target}: its texts cannot be shipped as "
                                              f"one residual ({part.reason}); use --format texts instead",
                                              part.error)
                h = part.unit.text_hash
                units[h] = part.unit
                residuals[h] = {"defines": dict(sorted(part.unit.define_lines.items()))}
                stages[stage] = h
            hashes = matrix.program_hashes(prog, target, keys, tick=tick)
            listed = sorted(set(hashes))
            index = {h: k for k, h in enumerate(listed)}
            per_target[target] = {"stages": stages, "programs": listed,
                                  "variants": dict(zip(codes, (index[h] for h in hashes)))}
        programs[name] = {"stages": dict(sorted(prog.stages.items())), "axes": axes, "order": order,
                          "targets": per_target}
    doc = {"format": MATRIX_FORMAT, "targets": list(targets), "programs": programs,
           "residuals": residuals}
    return doc, units


def write_matrix_bundle(doc: Mapping, units: Mapping, root: str, out_dir: str) -> dict:
    """Write the matrix bundle (whole, to a temporary folder renamed over ``out_dir``)."""
    files = {MANIFEST: manifest_bytes(doc)}
    for h, unit in sorted(units.items()):
        files[blob_path(h)] = unit.text.encode("utf-8")
        files[origin_path(h)] = origin_bytes(unit.to_origin_json(lambda p: os.path.relpath(p, root)))
    written = write_tree(out_dir, files)
    variants = sum(len(t["variants"]) for e in doc["programs"].values() for t in e["targets"].values())
    programs = sum(len(t["programs"]) for e in doc["programs"].values() for t in e["targets"].values())
    return {"variants": variants, "programs": programs, "blobs": len(units), "files_written": written,
            "manifest_bytes": len(files[MANIFEST]), "bytes": sum(map(len, files.values()))}
