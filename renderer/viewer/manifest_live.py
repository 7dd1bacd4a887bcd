"""programs.toml edited while the viewer runs: the new manifest checked, the view carried over
and the program cache moved onto it, at one frame boundary, or nothing at all.

::

    watcher: programs.toml saved (debounced with the shader files)
      -> frame boundary: load_manifest (TOML, stage files, axes, constraints, sets: ManifestError
         at file:line:col) -> checked for the renderer (the programs it draws; every set as
         RenderSettings) -> base settings and view state under it (``follow_manifest``: notes)
         -> ProgramCache.adopt_manifest (all or nothing) -> the frame's programs built
      any failure: the old manifest, settings and programs keep drawing; the error shows in the
      window (as a shader error) until a save that adopts; a shader save retries a manifest
      that failed on a shader

Axis defaults: a frame's axis that sits at the manifest's default follows a new default (the
command line's values at start are RenderSettings' defaults, which mirror the shipped
manifest's; an axis given another value keeps it).  A value, set or overlay the new manifest
no longer has falls back to the default, with a note.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time

from shaderkit.errors import ManifestError, ShaderSourceError, UsageError
from shaderkit.programs import load_manifest
from shaderkit.renderer.scene.settings import AXIS_FIELDS, RenderSettings

from .state import GROUPS, Choices, ViewState

PIPELINE_PROGRAMS = ("atmosphere_bg", "tile", "compose", "ssao", "ssao_blur", "ssao_upsample", "shadowmap")
SETTINGS_DEFAULTS = RenderSettings().axis_values()   # what the command line starts from


def manifest_defaults(manifest) -> dict[str, int]:
    return {name: axis.default for name, axis in manifest.axes.items()}


def check_for_renderer(manifest, base: RenderSettings) -> None:
    """What ``load_manifest`` cannot know: the renderer draws these programs, and every set must
    be RenderSettings (its axes settings the renderer has, its runtime parameters fields)."""
    missing = [p for p in PIPELINE_PROGRAMS if p not in manifest.programs]
    if missing:
        raise ManifestError(f"the renderer draws programs {', '.join(missing)}: missing from "
                            f"{manifest.path}", None)
    choices = Choices(manifest.scenes)
    known = {f.name for f in dataclasses.fields(RenderSettings)}
    for s in manifest.scenes.sets.values():
        unknown = [a for a, _ in s.values if a not in AXIS_FIELDS]
        if unknown:
            raise ManifestError(f"set {s.qualified}: the renderer has no setting for axis {unknown[0]}", s.site)
        for key, _ in s.runtime:
            if key not in known:
                raise ManifestError(f"set {s.qualified}: runtime parameter {key!r} is not a render setting",
                                    s.site)
        try:
            base.replace(**choices.set_fields(s.group, s.name))
        except UsageError as err:
            raise ManifestError(f"set {s.qualified}: {err}", s.site) from None


def follow_manifest(base: RenderSettings, state: ViewState, old_defaults: dict, manifest,
                    choices: Choices) -> tuple[RenderSettings, list[str]]:
    """``base`` under ``manifest`` (returned) and ``state`` changed in place; notes on each change.
    Raises ManifestError where the renderer does not take a new default."""
    notes, changes = [], {}
    axes = manifest.axes
    for axis, (name, encode, decode) in AXIS_FIELDS.items():
        spec = axes.get(axis)
        if spec is None:
            continue          # no program reads it any more
        value = encode(getattr(base, name))
        if value == old_defaults.get(axis, SETTINGS_DEFAULTS[axis]) and value != spec.default:
            notes.append(f"{axis} default {value} -> {spec.default}")
        elif value not in spec.values:
            notes.append(f"{axis} {value} is gone: back to its default {spec.default}")
        else:
            continue
        changes[name] = decode(spec.default)
    try:
        base = base.replace(**changes)
    except UsageError as err:
        raise ManifestError(f"the renderer does not take it: {err}", None) from None
    overlay = axes.get("OVERLAY_MODE")
    if overlay is not None:
        old = old_defaults.get("OVERLAY_MODE", SETTINGS_DEFAULTS["OVERLAY_MODE"])
        if state.overlay == old and overlay.default != old:
            notes.append(f"OVERLAY_MODE default {old} -> {overlay.default}")
            state.overlay = overlay.default
        elif state.overlay not in choices.overlays:
            notes.append(f"overlay {state.overlay} is gone: back to {overlay.default}")
            state.overlay = overlay.default
    for group in GROUPS:
        name = getattr(state, group)
        if name is not None and name not in choices.sets(group):
            notes.append(f"set {group}.{name} is gone: {group} off")
            setattr(state, group, None)
    return base, notes


class ManifestMixin:
    """Keeps ``self.manifest`` (adopted), ``self.choices`` and ``self._manifest_error`` current."""

    def _load_start_manifest(self, path: str, settings: RenderSettings) -> None:
        """At start-up (no GL yet): the manifest, the view's choices and base settings under it."""
        from .state import strip_effects

        self.manifest_path = path
        self.manifest = load_manifest(path)
        self._manifest_digest = _digest(path)
        self._manifest_error: str | None = None
        self.choices = Choices(self.manifest.scenes)
        check_for_renderer(self.manifest, settings)
        base = strip_effects(settings, self.choices)
        self.base, notes = follow_manifest(base, self.state, SETTINGS_DEFAULTS, self.manifest, self.choices)
        for text in notes:
            self.log(f"view: {path}: {text}")

    def _manifest_due(self, paths: set[str], shaders_changed: bool) -> bool:
        """Whether to (re)load the manifest: it was saved, or a shader save may fix why it failed."""
        import os

        if os.path.abspath(self.manifest_path) in paths:
            return True
        return shaders_changed and self._manifest_error is not None

    def _apply_manifest(self) -> None:
        """Load, check and adopt programs.toml as it is on disk now (GL thread, frame boundary)."""
        start = time.perf_counter()
        digest = _digest(self.manifest_path)
        if digest == self._manifest_digest and self._manifest_error is None:
            return            # saved unchanged (an editor touching it)
        old = (self.manifest, self.base, dataclasses.replace(self.state), self.choices)
        try:
            manifest = load_manifest(self.manifest_path)
            check_for_renderer(manifest, self.base)
            choices = Choices(manifest.scenes)
            state = dataclasses.replace(self.state)
            base, notes = follow_manifest(self.base, state, manifest_defaults(self.manifest), manifest, choices)
            state.settings(base, self._sun_at, choices)   # every chosen set as RenderSettings
        except (ShaderSourceError, UsageError) as err:   # UsageError: RenderSettings refuses it
            return self._manifest_failed(str(err), digest)
        report = self.cache.adopt_manifest(manifest)
        if not report.ok:
            return self._manifest_failed(_not_adopted(report.failed), digest, report)
        self.manifest, self.base, self.choices = manifest, base, choices
        self._restore(state)
        self.panel.choices = choices
        self._good_state = None
        in_use, linked = set(self.cache.handles), self.cache.stats.compiles
        try:                  # the frame's programs under it, before anything is drawn with it
            self.pipeline.programs_for(self.settings())
        except (ShaderSourceError, UsageError) as err:   # ProgramBuildError, ...: back to the old one
            text = getattr(err, "text", None) or str(err)
            self.manifest, self.base, _, self.choices = old
            self._restore(old[2])
            self.panel.choices = self.choices
            back = self.cache.adopt_manifest(self.manifest)
            if not back.ok:
                text += "\n(and the previous manifest no longer builds: " + _not_adopted(back.failed) + ")"
            return self._manifest_failed(text, digest, report)
        self._manifest_digest, self._manifest_error = digest, None
        ms = (time.perf_counter() - start) * 1e3
        compiled = report.compiled + self.cache.stats.compiles - linked
        new = sorted(str(k) for k in set(self.cache.handles) - in_use)   # variants the frame needs now
        relinked = sorted({k.program for k in report.relinked} | {k.split("[")[0] for k in new})
        note = (f"programs.toml adopted ({compiled} compiled"
                + (f"; new programs for {', '.join(relinked)}" if relinked else "")
                + (f"; {len(report.dropped)} variant(s) dropped" if report.dropped else "") + f"; {ms:.0f} ms)")
        self._note(note)
        if compiled:
            self._last_compile = note        # the panel's note on the last compile
        for text in notes:
            self._note(f"programs.toml: {text}")
        self._event("manifest", ok=True, notes=notes, ms=round(ms, 2), **report.as_json(),
                    new=new, linked=compiled)
        self._touch()

    def _manifest_failed(self, text: str, digest: str, report=None) -> None:
        self._manifest_digest, self._manifest_error = digest, text
        self.log(f"view: {text.rstrip()}")
        self._note("manifest error: programs.toml not adopted, the last good one keeps drawing")
        self._event("manifest", ok=False, error=text, **({} if report is None else report.as_json()))
        self._touch()


def _not_adopted(failed: dict) -> str:
    key, text = next(iter(failed.items()))
    return f"programs.toml not adopted: {key} does not build\n{text}"


def _digest(path: str) -> str | None:
    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return None
