"""The matrix bundle (``build --variants all``) and how bundles are written: whole or not at all."""

from __future__ import annotations

import copy
import fcntl
import hashlib
import json
import os
import pty
import resource
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from shaderkit import bundle
from shaderkit.build import build_bundle
from shaderkit.bundle import BundleError, read_bundle
from shaderkit.matrix import matrix_keys
from shaderkit.matrix_bundle import MATRIX_FORMAT, matrix_variant, variant_code, variant_text
from shaderkit.programs import load_manifest
from shaderkit.variants import VariantResolver
from tests.pty_support import read_until
from tests.shaderkit.test_variants import MANIFEST, SOURCES

ROOT = Path(__file__).resolve().parents[2]
CLI = ROOT / "cli.py"


@pytest.fixture
def project(tmp_path):
    root = tmp_path / "shaders"
    for name, text in {**SOURCES, "programs.toml": MANIFEST}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_matrix_bundle_gives_every_variant_its_program_and_exact_lines(project, tmp_path):
    out = tmp_path / "dist"
    counts = build_bundle(str(project / "programs.toml"), "all", out_dir=str(out))
    b = read_bundle(str(out))
    assert b.manifest["format"] == MATRIX_FORMAT
    manifest = load_manifest(project / "programs.toml")
    resolver = VariantResolver(manifest)
    variants = 0
    for name, program in manifest.programs.items():
        for values in matrix_keys(resolver, program):
            for target in manifest.targets:
                variants += 1
                build = resolver.resolve(resolver.key(program, values), target)
                phash, stages = matrix_variant(b.manifest, name, target, values)
                assert phash == build.program_hash
                for stage, h in stages.items():
                    unit = b.unit(h)
                    text = variant_text(b.texts[h], b.manifest["residuals"][h]["defines"], values)
                    assert text.count("\n") == b.texts[h].count("\n")   # no line moves
                    for n, line in enumerate(text.split("\n")[:-1], 1):
                        path, src = unit.locate(n)
                        if not path.startswith("<"):   # a source line: exactly that line
                            assert (project / path).read_text().split("\n")[src - 1] == line
    assert counts["variants"] == variants == (24 + 2) * 2
    # one residual per stage file and target (main.vert, main.frag, other.frag): not one per text
    assert counts["blobs"] == len(b.texts) == 3 * 2


def test_matrix_bundle_is_byte_reproducible_and_rewrites_nothing_unchanged(project, tmp_path):
    outs = []
    for k in range(2):
        out = tmp_path / f"dist{k}"
        build_bundle(str(project / "programs.toml"), "all", out_dir=str(out))
        outs.append(_digest(out))
    assert outs[0] == outs[1] and "manifest.json" in outs[0]
    again = build_bundle(str(project / "programs.toml"), "all", out_dir=str(tmp_path / "dist0"))
    assert again["files_written"] == 0 and _digest(tmp_path / "dist0") == outs[0]
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("edit, why", [
    (lambda d: d["programs"]["main"]["targets"]["gl330"]["variants"].update({"0": 0}), "variant code '0'"),
    (lambda d: d["programs"]["main"]["targets"]["gl330"]["variants"].update({"000": 10 ** 6}), "program index"),
    (lambda d: d["programs"]["main"]["targets"]["gl330"]["stages"].update(fragment="ab" * 32), "no residual"),
    (lambda d: d["programs"]["main"].update(order=["UNUSED", "MODE", "FOG"]), "sorted 'axes'"),
    (lambda d: d.update(residuals=[]), "'residuals' is not an object"),
    (lambda d: d["programs"]["main"]["targets"]["gl330"]["programs"].append("x"), "64-hex-digit"),
])
def test_malformed_matrix_manifests_are_refused(project, tmp_path, edit, why):
    build_bundle(str(project / "programs.toml"), "all", out_dir=str(tmp_path / "dist"))
    doc = json.loads((tmp_path / "dist" / "manifest.json").read_text())
    assert bundle.read_manifest(bundle.manifest_bytes(doc)) == doc
    bad = copy.deepcopy(doc)
    edit(bad)
    with pytest.raises(BundleError, match=why):
        bundle.read_manifest(bundle.manifest_bytes(bad), "dist/manifest.json")


def test_variant_codes():
    axes = {"A": {"values": [0, 1, 2]}, "B": {"values": list(range(40))}, "C": {"values": [5, 7]}}
    assert variant_code(["A", "C"], axes, {"A": 2, "C": 7}) == "21"
    assert variant_code(["A", "B"], axes, {"A": 1, "B": 39}) == "1.39"   # more than 36 values
    with pytest.raises(BundleError):
        variant_code(["A"], axes, {"A": 3})
    # and back: the codes' values, and the names a table lists
    assert bundle.variant_values({"axes": axes, "order": ["A", "C"]}, "21") == {"A": 2, "C": 7}
    assert bundle.variant_values({"axes": axes, "order": ["A", "B"]}, "1.39") == {"A": 1, "B": 39}
    entry = {"axes": axes, "order": ["A", "C"],
             "targets": {"gl330": {"stages": {}, "programs": ["p"], "variants": {"21": 0, "00": 0}}}}
    assert bundle.variant_names(entry, "gl330") == ["A=0,C=5", "A=2,C=7"]
    assert bundle.variant_names(entry, "es300") == []


def _fsize_limit(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of the signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


@pytest.mark.parametrize("which", ["used", "all"])
def test_a_failed_write_leaves_the_previous_bundle_as_it_was(project, tmp_path, which):
    out = tmp_path / "dist"
    build_bundle(str(project / "programs.toml"), which, out_dir=str(out))
    before = _digest(out)
    (project / "lib" / "leaf.glsl").write_text(SOURCES["lib/leaf.glsl"].replace("0.5", "0.25") + "// more\n")
    # a real failure midway: files may not grow past 1,000 bytes, so the small texts are
    # written and the manifest (larger) fails with EFBIG, as on a full disk
    limit = 1000
    assert (out / "manifest.json").stat().st_size > limit
    assert any(p.stat().st_size < limit for p in (out / "blobs").iterdir())
    proc = subprocess.run([sys.executable, str(CLI), "build", "--root", str(project), "--out", str(out),
                           "--variants", which], capture_output=True, text=True, timeout=120,
                          preexec_fn=_fsize_limit(limit), cwd=ROOT, check=False)
    assert proc.returncode == 2, proc.stderr
    assert "cannot write the bundle" in proc.stderr and "Traceback" not in proc.stderr
    assert _digest(out) == before and _leftovers(tmp_path) == []
    # and without the limit the new bundle replaces it whole
    build_bundle(str(project / "programs.toml"), which, out_dir=str(out))
    assert _digest(out) != before and _leftovers(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize("command", [["variants"], ["build", "--variants", "all"]])
def test_ctrl_c_stops_at_once_with_130_and_no_traceback(tmp_path, command):
    """On the project's own shaders, stderr a terminal: SIGINT (what Ctrl-C sends) once the
    progress bar shows the work has started."""
    out = tmp_path / "dist"
    args = [sys.executable, str(CLI), *command, "--root", str(ROOT / "shaders")]
    if command[0] == "build":
        args += ["--out", str(out)]
        subprocess.run([sys.executable, str(CLI), "build", "--root", str(ROOT / "shaders"), "--out", str(out),
                        "--variants", "defaults"], check=True, capture_output=True, timeout=120)
        before = _digest(out)
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=slave, cwd=ROOT)
    os.close(slave)
    try:
        err = read_until(master, b"%|", 60)    # the bar: counts, then an ETA
        assert b"%|" in err, err
        sent = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        stopped = time.perf_counter() - sent
        err += read_until(master, b"\0", 1)
    finally:
        os.close(master)
    text = err.decode(errors="replace")
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert stopped < 1.0, stopped
    if command[0] == "build":
        assert _digest(out) == before and _leftovers(tmp_path) == []


def test_build_writes_the_matrix_of_the_default_sets_and_texts_on_request(project, tmp_path):
    """``build``'s default: residuals and a table of the reachable variants, whose program
    hashes are those of every variant's texts (``--format texts``)."""
    import json

    from shaderkit.bundle import FORMAT, variant_entry

    build_bundle(str(project / "programs.toml"), "used", out_dir=str(tmp_path / "m"))
    build_bundle(str(project / "programs.toml"), "used", out_dir=str(tmp_path / "t"), format="texts")
    matrix = json.loads((tmp_path / "m" / "manifest.json").read_text())
    texts = json.loads((tmp_path / "t" / "manifest.json").read_text())
    assert (matrix["format"], texts["format"]) == (MATRIX_FORMAT, FORMAT)
    for name, entry in texts["programs"].items():
        for variant, per_target in entry["variants"].items():
            for target, v in per_target.items():
                assert variant_entry(matrix["programs"][name], variant, target)["program"] == v["program"]
    assert sum(len(t["variants"]) for e in matrix["programs"].values() for t in e["targets"].values()) == \
        sum(len(per) for e in texts["programs"].values() for per in e["variants"].values())
