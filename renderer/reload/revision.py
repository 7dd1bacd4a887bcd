"""A complete revision as the reload client hands it to the frame loop: the manifest, every
text and origin map it names, and the lookups over them (variants of a target, their ``Unit``s,
``ProgramCache.reload``'s arguments).

``reload.client`` fetches and publishes revisions; a matrix revision (``serve --variants all``)
makes a variant's texts from the residuals here, on the frame loop's side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from shaderkit import bundle
from shaderkit.bundle import unit_from_blob, variant_name
from shaderkit.matrix_bundle import variant_text
from shaderkit.unit import Unit

__all__ = ["Revision", "RevisionError"]


class RevisionError(Exception):
    """A response that cannot be part of a complete revision (bad status, hash mismatch,
    a malformed manifest or origin map: ``BundleError``'s text)."""


@dataclass(frozen=True, eq=False)
class Revision:
    number: int                       # the server's, or counted by the client for a static bundle
    epoch: str | None                 # server life; "static" for a bundle on a static server
    manifest: dict
    texts: Mapping[str, str]          # text hash -> flattened text (every stage of the targets)
    origins: Mapping[str, dict]       # text hash -> origin map JSON (paths relative to the root)
    received: float                   # time.monotonic() when the manifest arrived
    fetched: float                    # ... when every blob of it was held
    _units: dict = field(default_factory=dict, repr=False)

    @property
    def errors(self) -> list:
        """Build errors of the server's newest attempt (this revision is the last good one)."""
        return list(self.manifest.get("errors", ()))

    @property
    def is_matrix(self) -> bool:
        """A matrix revision (``serve --variants all``): one residual text per stage, a variant
        table; a variant's texts are the residuals with its define lines set."""
        return self.manifest.get("format") == bundle.MATRIX_FORMAT

    def variants(self, target: str, only=None):
        """(program, variant name, {"program": hash, "stages": {stage: text hash}}) at ``target``;
        ``only``: (program, variant name) pairs to list (a matrix revision: all of its table
        when None, which can be many thousands)."""
        if not self.is_matrix:
            for row in bundle.variants(self.manifest, target):
                if only is None or row[:2] in only:
                    yield row
            return
        programs = self.manifest["programs"]
        wanted = only if only is not None else (
            (name, v) for name, e in sorted(programs.items()) for v in bundle.variant_names(e, target))
        for program, variant in sorted(wanted):
            entry = programs.get(program)
            found = bundle.variant_entry(entry, variant, target) if entry is not None else None
            if found is not None:
                yield program, variant, dict(found, values=bundle.parse_variant_name(variant))

    def unit(self, text_hash: str) -> Unit:
        unit = self._units.get(text_hash)
        if unit is None:
            unit = self._units[text_hash] = unit_from_blob(self.texts[text_hash],
                                                           self.origins.get(text_hash),
                                                           bundle.origin_path(text_hash))
        return unit

    def units(self, stages: Mapping[str, str], values: Mapping | None = None) -> dict[str, Unit]:
        """The stage units of a variant: its texts, or (``values`` given: a matrix revision)
        its residuals with their define lines set to ``values`` (no line moves, so the
        residual's origin map holds)."""
        if values is None:
            return {stage: self.unit(h) for stage, h in stages.items()}
        out = {}
        for stage, h in stages.items():
            text = variant_text(self.texts[h], self.manifest["residuals"][h]["defines"], values)
            out[stage] = unit_from_blob(text, self.origins.get(h), bundle.origin_path(h))
        return out

    def entry_units(self, entry: Mapping) -> dict[str, Unit]:
        """``units`` of a row of ``variants``."""
        return self.units(entry["stages"], entry.get("values"))

    def reload_args(self, target: str, keys=None):
        """``ProgramCache.reload``'s arguments: ({program hash: {stage: Unit}}, {VariantKey: hash}).
        ``keys``: the VariantKeys to give (a matrix revision: only those are made)."""
        only = None if keys is None else {(k.program, variant_name(k)) for k in keys}
        by_hash, out = {}, {}
        for program, variant, entry in self.variants(target, only):
            out[bundle.variant_key(program, variant)] = entry["program"]
            if entry["program"] not in by_hash:
                by_hash[entry["program"]] = self.entry_units(entry)
        return by_hash, out
