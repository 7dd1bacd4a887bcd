"""Path display: relative to the working directory when inside it, so editors can jump."""

from __future__ import annotations

import os


def display_path(path: str) -> str:
    if not os.path.isabs(path):
        return path
    try:
        rel = os.path.relpath(path)
    except ValueError:  # other drive on Windows
        return path
    return path if rel.startswith("..") else rel
