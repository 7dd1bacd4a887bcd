"""The editor's side of the sources: unsaved buffers over the disk, the project root, and the
manifest parsed from a buffer."""

from __future__ import annotations

import hashlib
import os
import re
import tomllib

from ..errors import ManifestError, Site, SourceReadError
from ..programs import Manifest, parse_manifest
from ..source import FileSystemLoader

MANIFEST = "programs.toml"


class OverlayLoader(FileSystemLoader):
    """The disk, with the editor's unsaved buffers ({canonical path: text}) in front of it."""

    def __init__(self, buffers: dict | None = None):
        self.buffers: dict[str, bytes] = {}
        self._keys: dict[str, tuple] = {}
        self.set_buffers(buffers or {})

    def set_buffers(self, buffers: dict) -> set[str]:
        """Replace the buffers; returns the paths whose content (as the preprocessor sees it) changed."""
        new = {os.path.realpath(p): (t.encode("utf-8", "surrogateescape") if isinstance(t, str) else t)
               for p, t in buffers.items()}
        changed = {p for p in set(new) | set(self.buffers) if new.get(p) != self.buffers.get(p)}
        self.buffers = new
        self._keys = {p: (hashlib.sha1(b).hexdigest(), len(b), "buffer") for p, b in new.items()}
        return changed

    def stat_key(self, path: str):
        key = self._keys.get(path)
        return key if key is not None else super().stat_key(path)

    def read(self, path: str) -> bytes:
        data = self.buffers.get(path)
        return data if data is not None else super().read(path)

    def text(self, path: str) -> str | None:
        """Decoded text of a buffer or file (undecodable bytes replaced), None if unreadable."""
        try:
            return self.read(os.path.realpath(path)).decode("utf-8", "replace")
        except (SourceReadError, OSError):
            return None


def find_root(path: str, explicit: str | None = None) -> str | None:
    """The folder with the project's programs.toml: ``explicit``, else the nearest one upwards."""
    if explicit:
        return os.path.realpath(explicit)
    d = os.path.dirname(os.path.realpath(path))
    while True:
        if os.path.isfile(os.path.join(d, MANIFEST)):
            return d
        up = os.path.dirname(d)
        if up == d:
            return None
        d = up


def load_manifest_text(path: str, text: str) -> Manifest:
    """``programs.load_manifest`` on a text (an unsaved buffer); errors carry file:line:col."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(err))
        site = Site(path, int(m.group(1)), int(m.group(2))) if m else Site(path, 1)
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(err))
        raise ManifestError(f"malformed TOML: {msg}", site) from None
    return parse_manifest(data, path, text)
