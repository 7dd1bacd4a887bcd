"""A folder written whole: into a temporary folder beside it, then swapped in by one rename.

An error or an interrupt midway (disk full, Ctrl-C) removes the temporary folder and leaves the
folder as it was; readers see the old tree or the new one, never a mix.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
from collections.abc import Mapping

from .errors import ShaderkitError


class TreeWriteError(ShaderkitError, OSError):
    """The folder could not be written; it holds what it held before."""

    def __init__(self, message: str, where: str):
        super().__init__(f"{where}: {message}")


def write_tree(out_dir: str, files: Mapping[str, bytes]) -> int:
    """Make ``out_dir`` hold exactly ``files`` (relative path -> bytes): written into a temporary
    folder beside it, then swapped in by one rename.  On any error or interrupt (disk full,
    Ctrl-C) the temporary folder goes and ``out_dir`` keeps its previous bundle.  Files whose
    bytes did not change are hard links to the previous ones.  Returns how many changed."""
    out_dir = os.path.abspath(out_dir)
    if os.path.lexists(out_dir) and not os.path.isdir(out_dir):
        raise TreeWriteError("exists and is not a folder", out_dir)
    parent, base = os.path.split(out_dir)
    try:
        os.makedirs(parent, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f".{base}.", suffix=".tmp", dir=parent)
    except OSError as err:
        raise TreeWriteError(f"cannot write the bundle here: {err.strerror or err}", out_dir) from None
    try:
        os.chmod(tmp, 0o755)
        written = 0
        for rel in sorted(files):
            data, path, old = files[rel], os.path.join(tmp, rel), os.path.join(out_dir, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            if _same_bytes(old, data):
                try:
                    os.link(old, path)
                    continue
                except OSError:
                    pass
            else:
                written += 1
            with open(path, "wb") as fh:
                fh.write(data)
        _swap_in(tmp, out_dir)
    except OSError as err:   # disk full, file too large, permissions: the old bundle stays
        shutil.rmtree(tmp, ignore_errors=True)
        raise TreeWriteError(f"cannot write the bundle ({err.strerror or err}); the previous one is "
                             f"unchanged", out_dir) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return written


def _same_bytes(path: str, data: bytes) -> bool:
    try:
        if os.path.getsize(path) != len(data):
            return False
        with open(path, "rb") as fh:
            return fh.read() == data
    except OSError:
        return False


def _swap_in(tmp: str, out_dir: str) -> None:
    """Put folder ``tmp`` at ``out_dir``: one atomic exchange where Linux has renameat2, else two
    renames (the old folder stays beside as ``.NAME.*.old`` should the second fail)."""
    if not os.path.isdir(out_dir):
        os.rename(tmp, out_dir)
        return
    if not _exchange(tmp, out_dir):
        parent, base = os.path.split(out_dir)
        old = tempfile.mkdtemp(prefix=f".{base}.", suffix=".old", dir=parent)
        os.rename(out_dir, os.path.join(old, base))
        os.rename(tmp, out_dir)
        tmp = old
    shutil.rmtree(tmp, ignore_errors=True)   # now the previous bundle


def _exchange(a: str, b: str) -> bool:
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0
