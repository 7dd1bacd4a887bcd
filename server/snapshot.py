"""Reading the shader tree once into an in-memory ``Snapshot`` that a build cannot tear.

Every file is stat'ed, read, and stat'ed again: a file that changes (size, mtime, inode)
while it is read, or whose mtime is younger than the quiet period, makes the snapshot
``Unstable`` and the caller retries later.  That covers editors that write in chunks, and
the rename dance of atomic saves (a path missing for a moment is just another change).

Only regular files under the root (after resolving symlinks) with an allowed extension are
taken; hidden names and editor droppings (``4913``, ``x~``, ``.x.swp``, ``x___jb_tmp___``) are
not, so they can never be served.
"""

from __future__ import annotations

import hashlib
import os
import stat as stat_mod
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping


class TreeTooLarge(OSError):
    """The tree is over ``max_files`` or ``max_tree_bytes``: no snapshot, nothing published."""


class Unstable(Exception):
    """The tree changed while it was read, or was written too recently: read it again later."""


@dataclass(frozen=True)
class Snapshot:
    root: str                              # real path of the shader root
    files: Mapping[str, bytes]             # posix path relative to root -> bytes
    digests: Mapping[str, str]             # same keys -> sha1 hex (the file ETag)
    skipped: tuple[str, ...] = ()          # why some paths were left out (symlinks out, size)
    taken_ns: int = field(default=0, compare=False)
    left_out: Mapping[str, str] = field(default_factory=dict, compare=False)   # rel -> why

    def same_content(self, other: "Snapshot | None") -> bool:
        return other is not None and dict(self.digests) == dict(other.digests)

    def changed_paths(self, other: "Snapshot | None") -> set[str]:
        """Absolute paths added, removed or edited since ``other`` (all of them when None)."""
        old = dict(other.digests) if other is not None else {}
        rels = {r for r in self.digests.keys() | old.keys() if self.digests.get(r) != old.get(r)}
        return {os.path.join(self.root, r) for r in rels}

    def absolute(self) -> dict[str, bytes]:
        return {os.path.join(self.root, rel): data for rel, data in self.files.items()}


def is_candidate(name: str, extensions: tuple[str, ...]) -> bool:
    """Names an editor leaves behind are never part of a snapshot."""
    return (not name.startswith(".") and not name.endswith("~")
            and name.endswith(tuple(extensions)))


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root + os.sep)


def read_snapshot(root: str, *, extensions: tuple[str, ...], max_file_bytes: int,
                  max_tree_bytes: int, max_files: int, quiet_ns: int = 0) -> Snapshot:
    """Read every candidate file under ``root`` once.  Raises ``Unstable`` or ``OSError``."""
    real_root = os.path.realpath(root)
    if not os.path.isdir(real_root):
        raise FileNotFoundError(f"shader root {root} is not a folder")
    files: dict[str, bytes] = {}
    skipped: list[str] = []
    total = 0
    now = time.time_ns()
    for dirpath, dirnames, filenames in os.walk(real_root, followlinks=False):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in sorted(filenames):
            if not is_candidate(name, extensions):
                continue
            full = os.path.join(dirpath, name)
            rel = os.path.relpath(full, real_root).replace(os.sep, "/")
            try:
                rel.encode("utf-8")
            except UnicodeEncodeError:
                skipped.append(f"{rel!r}: name is not UTF-8")
                continue
            data = _read_one(full, real_root, rel, max_file_bytes, skipped, now, quiet_ns)
            if data is None:
                continue
            total += len(data)
            if len(files) >= max_files:
                raise TreeTooLarge(f"the shader root holds more than {max_files} source files "
                                   f"(the limit, ServerConfig.max_files): refusing to snapshot it, so edits "
                                   "are not published "
                                   "until the tree is back under it")
            if total > max_tree_bytes:
                raise TreeTooLarge(f"the shader root's source files are over {max_tree_bytes} bytes "
                                   f"together (the limit, ServerConfig.max_tree_bytes): refusing to snapshot "
                                   "it, so edits are not "
                                   "published until the tree is back under it")
            files[rel] = data
    digests = {rel: hashlib.sha1(data).hexdigest() for rel, data in files.items()}
    left_out = {}
    for entry in skipped:
        rel, _, why = entry.partition(": ")
        left_out[rel] = why
    return Snapshot(real_root, MappingProxyType(files), MappingProxyType(digests),
                    tuple(skipped), now, MappingProxyType(left_out))


def _read_one(full: str, root: str, rel: str, max_bytes: int, skipped: list, now: int,
              quiet_ns: int) -> bytes | None:
    try:
        lst = os.lstat(full)
        if stat_mod.S_ISLNK(lst.st_mode):
            target = os.path.realpath(full)
            if not _inside(target, root):
                skipped.append(f"{rel}: symlink to outside the root")
                return None
        else:
            target = full
        before = os.stat(target)
        if not stat_mod.S_ISREG(before.st_mode):
            return None
        if before.st_size > max_bytes:
            skipped.append(f"{rel}: {before.st_size} bytes, over the {max_bytes} byte limit")
            return None
        if quiet_ns and now - before.st_mtime_ns < quiet_ns:
            raise Unstable(f"{rel} was written {(now - before.st_mtime_ns) / 1e6:.0f} ms ago")
        # O_NOFOLLOW: the path checked above is the one read, not a link swapped in since
        fd = os.open(target, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        try:
            chunks = []
            while chunk := os.read(fd, 1 << 20):
                chunks.append(chunk)
            during = os.fstat(fd)
        finally:
            os.close(fd)
        after = os.stat(target)
    except FileNotFoundError:
        raise Unstable(f"{rel} vanished while it was read") from None
    except PermissionError:
        skipped.append(f"{rel}: not readable")
        return None
    except OSError as err:  # ELOOP: a symlink appeared where a file was
        raise Unstable(f"{rel}: {err.strerror}") from None
    data = b"".join(chunks)
    ident = (before.st_ino, before.st_size, before.st_mtime_ns)
    if ident != (during.st_ino, during.st_size, during.st_mtime_ns) or \
            ident != (after.st_ino, after.st_size, after.st_mtime_ns) or len(data) != before.st_size:
        raise Unstable(f"{rel} changed while it was read")
    return data
