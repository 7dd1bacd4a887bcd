"""The README's set-up commands and CI agree: CI runs exactly the documented test command."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands() -> list[str]:
    lines = (ROOT / "README.md").read_text().splitlines()
    start = lines.index("## Set-up (fresh Debian 12)")
    end = next(k for k in range(start + 1, len(lines)) if lines[k].startswith("## "))
    return [l.strip() for l in lines[start:end] if l.startswith("    ")]


def test_readme_has_exactly_two_setup_commands():
    cmds = _commands()
    assert len(cmds) == 2
    assert "glslang-tools" in cmds[1] and "chromium" in cmds[1] and "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci/run").read_text().splitlines()
    assert _commands()[1] in ci
