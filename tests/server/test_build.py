"""Snapshots and in-memory builds: what is read, what is built, how failures are mapped."""

from __future__ import annotations

import json
import os
import time

import pytest

from shaderkit.build import IncrementalBuilder, build_bundle, write_bundle
from shaderkit.bundle import MATRIX_FORMAT, variant_entry
from shaderkit.server.build import SnapshotBuilder, render_diagnostic
from shaderkit.server.config import DEFAULT_EXTENSIONS, ServerConfig, ServerConfigError
from shaderkit.server.snapshot import Unstable, read_snapshot

from .live_support import MANIFEST, SECRET

LIMITS = dict(extensions=DEFAULT_EXTENSIONS, max_file_bytes=1 << 20, max_tree_bytes=1 << 24, max_files=100)


def snap(root, **kw):
    return read_snapshot(str(root), **{**LIMITS, **kw})


def test_snapshot_takes_sources_only(project):
    for junk in ("4913", "main.frag~", ".main.frag.swp", "main.frag___jb_tmp___", "sedAbC123",
                 ".hidden.glsl", "notes.txt"):
        (project / junk).write_text("junk")
    (project / ".git").mkdir()
    (project / ".git" / "x.glsl").write_text("junk")
    s = snap(project)
    assert sorted(s.files) == ["lib/leaf.glsl", "main.frag", "main.vert", "other.frag", "programs.toml"]
    assert s.digests["main.frag"] == __import__("hashlib").sha1(s.files["main.frag"]).hexdigest()


def test_snapshot_never_follows_symlinks_out_of_the_root(project):
    os.symlink(project.parent / "secret.glsl", project / "leak.glsl")
    os.symlink(project.parent, project / "up")                 # a folder link: not walked
    os.symlink(project / "lib" / "leaf.glsl", project / "alias.glsl")  # inside: fine
    s = snap(project)
    assert "leak.glsl" not in s.files and not any(k.startswith("up/") for k in s.files)
    assert s.files["alias.glsl"] == s.files["lib/leaf.glsl"]
    assert any("leak.glsl" in why for why in s.skipped)
    assert all(SECRET not in data for data in s.files.values())


def test_snapshot_limits(project):
    (project / "big.glsl").write_bytes(b"x" * 2000)
    s = snap(project, max_file_bytes=1000)
    assert "big.glsl" not in s.files and any("big.glsl" in why for why in s.skipped)
    with pytest.raises(OSError, match="refusing"):
        snap(project, max_files=2)


def test_snapshot_of_a_tree_written_just_now_is_unstable(project):
    (project / "main.frag").write_text("void main() {}\n")
    with pytest.raises(Unstable, match="main.frag"):
        snap(project, quiet_ns=10**10)
    old = time.time() - 60
    for p in project.rglob("*"):
        os.utime(p, (old, old))
    assert "main.frag" in snap(project, quiet_ns=10**10).files


def test_build_matches_the_bundle_writer(project, tmp_path):
    """Same program table as ``cli.py build`` writes; texts are the bundle's blobs."""
    selection = ({"program": "main", "defines": {"FOG": f, "MODE": m}} for f in (0, 1) for m in (0, 1, 2))
    result = SnapshotBuilder(variants=tuple(selection), format="texts").build(snap(project))
    assert result.ok, result.errors
    builder = IncrementalBuilder(str(project / "programs.toml"),
                                 variants=[{"program": "main", "defines": {"FOG": f, "MODE": m}}
                                           for f in (0, 1) for m in (0, 1, 2)])
    write_bundle(builder.build(), builder.manifest, str(tmp_path / "dist"))
    bundle = json.loads((tmp_path / "dist" / "manifest.json").read_text())
    assert result.programs == bundle["programs"]
    assert result.targets == bundle["targets"]
    for digest, unit in result.blobs.items():
        assert (tmp_path / "dist" / "blobs" / f"{digest}.glsl").read_text() == unit.text
    assert set(result.programs["main"]["variants"]) == {
        f"FOG={f},MODE={m}" for f in (0, 1) for m in (0, 1, 2)}


def test_all_variants_is_the_matrix_bundle(project, tmp_path):
    """``--variants all`` serves what ``cli.py build --variants all`` writes: the matrix format."""
    result = SnapshotBuilder(variants="all").build(snap(project))
    assert result.ok, result.errors
    build_bundle(str(project / "programs.toml"), "all", out_dir=str(tmp_path / "dist"))
    bundle = json.loads((tmp_path / "dist" / "manifest.json").read_text())
    assert bundle["format"] == MATRIX_FORMAT
    assert (result.programs, result.residuals, result.targets) == (
        bundle["programs"], bundle["residuals"], bundle["targets"])
    for digest, unit in result.blobs.items():
        assert (tmp_path / "dist" / "blobs" / f"{digest}.glsl").read_text() == unit.text
    assert len(result.programs["main"]["targets"]["gl330"]["variants"]) == 6


def test_all_variants_after_edits_equal_a_fresh_build(project):
    """The matrix kept across edits (residuals adopting their keys' texts) serves what a
    fresh build serves: code-only edits, a #define nothing tests, a new #if, a new axis use."""
    builder = SnapshotBuilder(variants="all")
    assert builder.build(snap(project)).ok
    leaf = project / "lib" / "leaf.glsl"
    edits = [lambda t: t + "\nfloat extra() { return 2.0; }\n",
             lambda t: t + "\n#define NOBODY_TESTS_THIS 3\n",
             lambda t: t + "\n#if MODE == 2\nfloat only_mode2() { return 1.0; }\n#endif\n",
             lambda t: t + "\nfloat uses_fog() { return float(FOG); }\n"]
    for k, edit in enumerate(edits):
        leaf.write_text(edit(leaf.read_text()))
        kept = builder.build(snap(project))
        fresh = SnapshotBuilder(variants="all").build(snap(project))
        assert kept.ok and fresh.ok, (kept.errors, fresh.errors)
        assert (kept.programs, kept.residuals) == (fresh.programs, fresh.residuals), f"edit {k}"
        assert {h: u.text for h, u in kept.blobs.items()} == {h: u.text for h, u in fresh.blobs.items()}
    assert builder.matrix.adopted >= 2     # the first two edits walked no key


def test_all_variants_error_directive_names_a_variant(project):
    main = project / "main.frag"
    main.write_text(main.read_text().replace("void main()", "#if MODE == 2 && FOG == 1\n#error no fog in mode 2\n#endif\nvoid main()", 1))
    result = SnapshotBuilder(variants="all").build(snap(project))
    assert not result.ok and result.programs is None
    err = result.errors[0]
    line = main.read_text().split("\n").index("#error no fog in mode 2") + 1
    assert (err["location"], err["message"]) == (f"main.frag:{line}", "#error no fog in mode 2")
    assert err["variant"] == "FOG=1,MODE=2" and err["program"] == "main"


def test_default_variants_only(project):
    result = SnapshotBuilder(format="texts").build(snap(project))
    assert list(result.programs["main"]["variants"]) == ["FOG=0,MODE=0"]
    assert set(result.programs["main"]["variants"]["FOG=0,MODE=0"]) == {"gl330", "es300"}
    matrix = SnapshotBuilder().build(snap(project))       # the default format: a table of the same keys
    assert {t: list(v["variants"]) for t, v in matrix.programs["main"]["targets"].items()} == {
        "es300": ["00"], "gl330": ["00"]}
    for target in ("gl330", "es300"):                     # the same program identities
        assert variant_entry(matrix.programs["main"], "FOG=0,MODE=0", target)["program"] == \
            result.programs["main"]["variants"]["FOG=0,MODE=0"][target]["program"]


def test_the_default_sets_republish_from_residuals_equal_to_a_fresh_build(project):
    """The default format after edits (code, a #define, a new #if, an include that breaks and
    heals): what a fresh build serves, and an unresolvable revision is served key by key."""
    builder = SnapshotBuilder()
    assert builder.build(snap(project)).ok
    leaf = project / "lib" / "leaf.glsl"
    good = leaf.read_text()
    for text in (good + "\nfloat extra() { return 2.0; }\n", good + "\n#define NOBODY 3\n",
                 good + "\n#if MODE == 1\nfloat one() { return 1.0; }\n#endif\n"):
        leaf.write_text(text)
        kept, fresh = builder.build(snap(project)), SnapshotBuilder().build(snap(project))
        assert kept.ok and (kept.programs, kept.residuals) == (fresh.programs, fresh.residuals)
    leaf.write_text('#include "gone.glsl"\n' + good)
    broken = builder.build(snap(project))
    assert not broken.ok and broken.errors[0]["location"].startswith("lib/leaf.glsl:1")
    leaf.write_text(good)
    assert builder.build(snap(project)).residuals is not None


def test_build_reads_the_snapshot_not_the_disk(project):
    s = snap(project)
    (project / "lib" / "leaf.glsl").write_text("#error changed on disk after the snapshot\n")
    result = SnapshotBuilder().build(s)
    assert result.ok, result.errors


def test_rebuild_only_preprocesses_what_changed(project):
    builder = SnapshotBuilder(variants=tuple({"program": "main", "defines": {"FOG": f, "MODE": m}}
                                             for f in (0, 1) for m in (0, 1, 2)) + ({"program": "other"},),
                              format="texts")
    builder.build(snap(project))
    (project / "other.frag").write_text((project / "other.frag").read_text() + "// edited\n")
    before = len(builder.resolver.log)
    result = builder.build(snap(project))
    assert result.ok
    redone = builder.resolver.log[before:]
    assert redone and all(entry.startswith("other.frag") for entry in redone)


def test_missing_include_is_a_mapped_error(project):
    (project / "main.frag").write_text('// a\n\n#include "nope.glsl"\nvoid main() {}\n')
    result = SnapshotBuilder().build(snap(project))
    assert not result.ok and result.programs is None
    [err] = result.errors
    assert err["location"].startswith("main.frag:3") and "nope.glsl" in err["message"]
    assert err["source_text"] == '#include "nope.glsl"'
    assert err["program"] == "main" and err["stage"] == "fragment" and err["variant"] == "FOG=0,MODE=0"
    assert render_diagnostic(err).splitlines()[1] == '    #include "nope.glsl"'


def test_error_in_an_include_names_the_chain(project):
    (project / "lib" / "leaf.glsl").write_text('#pragma once\n#include "gone.glsl"\n')
    result = SnapshotBuilder().build(snap(project))
    [err] = result.errors
    assert err["location"].startswith("lib/leaf.glsl:2")
    assert err["included_from"] == [{"path": "main.frag", "line": 4}]
    assert "included from main.frag:4" in render_diagnostic(err)
    assert str(project) not in json.dumps(result.errors)      # paths are root-relative


def test_manifest_errors_are_mapped(project):
    (project / "programs.toml").write_text(MANIFEST.replace('values = [0, 1]\n', 'values = [0, 1\n', 1))
    [err] = SnapshotBuilder().build(snap(project)).errors
    assert err["path"] == "programs.toml" and err["line"] and "TOML" in err["message"]
    (project / "programs.toml").write_text(MANIFEST.replace('"other.frag"', '"gone.frag"'))
    [err] = SnapshotBuilder().build(snap(project)).errors
    assert "gone.frag" in err["message"] and err["path"] == "programs.toml"


def test_no_manifest_serves_files_only(project):
    (project / "programs.toml").unlink()
    result = SnapshotBuilder().build(snap(project))
    assert result.ok and result.programs == {} and not result.has_manifest


def test_an_include_that_appears_later_is_picked_up(project):
    builder = SnapshotBuilder()
    (project / "main.frag").write_text('#include "fog.glsl"\nvoid main() {}\n')
    assert not builder.build(snap(project)).ok
    (project / "fog.glsl").write_text("float fog() { return 1.0; }\n")
    result = builder.build(snap(project))
    assert result.ok, result.errors
    stages = variant_entry(result.programs["main"], "FOG=0,MODE=0", "es300")["stages"]
    texts = [result.blobs[h].text for h in stages.values()]
    assert any("float fog()" in t for t in texts)


@pytest.mark.parametrize("bad", [dict(port=70000), dict(debounce_ms=-1), dict(variants="some"),
                                 dict(max_body_bytes=0), dict(allowed_origins=("localhost",)),
                                 dict(default_longpoll_s=100.0)])
def test_config_is_validated(bad):
    with pytest.raises(ServerConfigError):
        ServerConfig(**bad)


def test_the_error_directive_finder_agrees_with_the_regex():
    """The fast look-up for a live #error finds what the multi-line regex finds."""
    import random

    from shaderkit.server.build import _ERROR_DIRECTIVE, _error_line_start

    rng = random.Random(7)
    parts = ["#", "error", " ", "\t", "\n", "x", "_", "// ", "errors", "#pragma ", "1", "#  "]
    for _ in range(3000):
        text = "".join(rng.choice(parts) for _ in range(rng.randint(0, 12)))
        m = _ERROR_DIRECTIVE.search(text)
        assert _error_line_start(text) == (m.start() if m else -1), repr(text)
