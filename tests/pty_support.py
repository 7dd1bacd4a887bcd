"""Reading a child's terminal in tests (a pty master): what a user sees, with a deadline."""

from __future__ import annotations

import os
import select
import time


def read_until(fd: int, needle: bytes, timeout: float) -> bytes:
    """Bytes from ``fd`` until ``needle`` appears, the child closes it, or ``timeout`` s pass."""
    out, end = b"", time.monotonic() + timeout
    while needle not in out and time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:   # the child closed the terminal
                break
            if not chunk:
                break
            out += chunk
    return out
