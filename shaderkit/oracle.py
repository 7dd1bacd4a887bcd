"""glslangValidator -E as an oracle for macro semantics, and token streams to compare with it.

Its output is not driver-ready (string ``#line``, the GOOGLE include extension), so the
comparison drops those, comments and whitespace, and looks at tokens only.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile

from .errors import CompilerUnavailableError

_TOKEN = re.compile(r"[A-Za-z_]\w*|\d[\w.]*|\.\d[\w.]*|<<=|>>=|\+\+|--|<<|>>|<=|>=|==|!=|&&|\|\||"
                    r"\^\^|[-+*/%&|^]=|\S")
_COMMENTS = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
_DROP_LINE = re.compile(r"\s*#\s*(line\b|extension\s+GL_GOOGLE_\w+)")


def token_stream(text: str) -> list[str]:
    text = _COMMENTS.sub(" ", text.replace("\\\n", ""))
    out: list[str] = []
    for line in text.split("\n"):
        if _DROP_LINE.match(line):
            continue
        out.extend(_TOKEN.findall(line))
    return out


def glslang_path() -> str:
    path = shutil.which("glslangValidator")
    if path is None:
        raise CompilerUnavailableError(
            "glslangValidator not found (Debian: apt-get install glslang-tools)")
    return path


def glslang_preprocess(path: str, *, defines: dict | None = None, include_dirs=(),
                       timeout: float = 20.0) -> tuple[int, str]:
    """Run ``glslangValidator -E`` on a file: (exit code, output)."""
    cmd = [glslang_path(), "-E"]
    cmd += [f"-D{k}={v}" if v != "" else f"-D{k}" for k, v in (defines or {}).items()]
    cmd += [f"-I{d}" for d in include_dirs]
    cmd.append(path)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return proc.returncode, proc.stdout + proc.stderr


def glslang_preprocess_text(text: str, stage_suffix: str = ".frag", **kw) -> tuple[int, str]:
    with tempfile.TemporaryDirectory(prefix="shaderkit-oracle-") as tmp:
        path = os.path.join(tmp, "unit" + stage_suffix)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        return glslang_preprocess(path, **kw)
