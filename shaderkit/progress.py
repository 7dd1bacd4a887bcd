"""Progress of the long commands on stderr: a bar with counts and an ETA on a terminal (tqdm),
else nothing until the one summary line at the end."""

from __future__ import annotations

import os
import sys
import time


class Progress:
    """``with Progress(total, "variants", "key") as p: p.update(n)``; ``p.summary``, when set,
    is printed at the end (the bar, if any, is gone by then).  ``scale``: counts as 1.2k, 3.4M
    (for counts in the thousands; small ones read better as they are)."""

    def __init__(self, total: int, desc: str, unit: str = "key", stream=None, scale: bool = True):
        self.stream = stream or sys.stderr
        self.total, self.desc, self.unit = total, desc, unit
        self.done = 0
        self.start = time.perf_counter()
        self.bar = None
        self.summary = ""
        if _is_terminal(self.stream):
            from tqdm import tqdm

            sized = _columns(self.stream) > 0   # a terminal without a size (some ptys): 80 columns
            self.bar = tqdm(total=total, desc=desc, unit=unit, file=self.stream, leave=False,
                            dynamic_ncols=sized, ncols=None if sized else 80,
                            nrows=None if sized else 24, unit_scale=scale,
                            mininterval=0.2)

    def update(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)

    def set_total(self, total: int) -> None:
        """Another count of the steps than announced (found on the way)."""
        self.total = total
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.refresh()

    def describe(self, text: str) -> None:
        """What is running now, after the counts on the bar; nothing without a bar."""
        if self.bar is not None:
            self.bar.set_postfix_str(text)

    def write(self, text: str) -> None:
        """A line on the stream, above the bar if there is one (not through it)."""
        if self.bar is not None:
            self.bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if self.bar is not None:
            self.bar.close()
        if kind is None and self.summary:
            print(self.summary, file=self.stream)

    @property
    def seconds(self) -> float:
        return time.perf_counter() - self.start


def _columns(stream) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        return 0


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
