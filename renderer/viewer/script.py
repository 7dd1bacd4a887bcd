"""Scripted input for ``view --script FILE``: timed keys, drags and wheel turns, checked up front.

A script is a JSON list of events, each fired before the frame it names is drawn (frames count
from 0) or, with ``"time"`` instead of ``"frame"``, once that many seconds have passed since the
first frame (for on-demand mode, where frames stop while nothing changes)::

    [{"frame": 2, "key": "O"},                          # a key press (+ release)
     {"frame": 3, "key": "Shift+O"},                    # with modifiers: Shift, Ctrl, Alt
     {"frame": 4, "drag": [40, -10], "button": "left"}, # press, move by (dx, dy) px, release
     {"frame": 5, "scroll": 2, "at": [160, 90]},        # wheel (+ towards), at a pixel
     {"frame": 6, "click": [600, 40]},                  # press + release at a pixel (the panel)
     {"time": 1.5, "key": "Escape"}]

``at`` is the cursor's pixel (x right, y down; default the window's centre); ``button`` is
left (orbit), right (pan) or middle.  Over the panel (Tab) clicks, drags and wheel turns go to
its widgets, not the camera.  A malformed script is a ``UsageError`` naming the event.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from shaderkit.errors import UsageError

BUTTONS = ("left", "right", "middle")
MODIFIERS = ("shift", "ctrl", "alt")
_KINDS = ("key", "drag", "scroll", "click")


@dataclass(frozen=True)
class ScriptEvent:
    kind: str                      # "key", "drag", "scroll" or "click"
    frame: int | None = None       # fire before this frame is drawn ...
    time: float | None = None      # ... or once this many seconds have passed
    key: str = ""                  # "O", "F5", "Escape", "Left", ... (keys.KEY_NAMES)
    mods: tuple = ()               # ("shift",) ...
    delta: tuple = (0.0, 0.0)      # drag: (dx, dy) pixels; scroll: (0, s)
    button: str = "left"
    at: tuple | None = None        # cursor pixel; None = the centre

    def due(self, frames_drawn: int, elapsed_s: float) -> bool:
        if self.frame is not None:
            return frames_drawn >= self.frame
        return elapsed_s >= self.time


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UsageError(f"{what}: want a number, got {value!r}")
    return float(value)


def _pair(value, what: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise UsageError(f"{what}: want [x, y], got {value!r}")
    return _number(value[0], what), _number(value[1], what)


def parse_key(text: str, known) -> tuple[str, tuple]:
    """'Shift+O' -> ('O', ('shift',)); the key must be one of ``known`` (case-insensitive)."""
    if not isinstance(text, str) or not text.strip():
        raise UsageError(f"want a key name like 'O' or 'Shift+O', got {text!r}")
    *mods, key = [part.strip() for part in text.split("+")]
    mods = tuple(m.lower() for m in mods)
    for m in mods:
        if m not in MODIFIERS:
            raise UsageError(f"key {text!r}: unknown modifier {m!r} (valid: Shift, Ctrl, Alt)")
    lookup = {k.lower(): k for k in known}
    if key.lower() not in lookup:
        raise UsageError(f"key {text!r}: unknown key {key!r} (e.g. A..Z, 0..9, F1..F12, Escape, "
                         f"Tab, Space, Enter, Left, Right, Up, Down, PageUp, PageDown)")
    return lookup[key.lower()], mods


def parse_script(data, known_keys) -> list[ScriptEvent]:
    """Events from the decoded JSON, in firing order (frame events first by frame, then time)."""
    if not isinstance(data, list):
        raise UsageError("script: want a JSON list of events")
    events = []
    for i, item in enumerate(data):
        where = f"script event {i}"
        if not isinstance(item, dict):
            raise UsageError(f"{where}: want an object, got {item!r}")
        kinds = [k for k in _KINDS if k in item]
        if len(kinds) != 1:
            raise UsageError(f"{where}: want exactly one of {', '.join(_KINDS)}, got {sorted(item)}")
        unknown = set(item) - {"frame", "time", "button", "at", *_KINDS}
        if unknown:
            raise UsageError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}")
        if ("frame" in item) == ("time" in item):
            raise UsageError(f"{where}: give one of 'frame' or 'time'")
        frame = time = None
        if "frame" in item:
            frame = item["frame"]
            if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
                raise UsageError(f"{where}: frame must be an integer >= 0, got {frame!r}")
        else:
            time = _number(item["time"], f"{where}: time")
            if time < 0:
                raise UsageError(f"{where}: time must be >= 0")
        kind = kinds[0]
        at = None if "at" not in item else _pair(item["at"], f"{where}: at")
        button = item.get("button", "left")
        if button not in BUTTONS:
            raise UsageError(f"{where}: button must be one of {', '.join(BUTTONS)}, got {button!r}")
        if kind == "key":
            try:
                key, mods = parse_key(item["key"], known_keys)
            except UsageError as err:
                raise UsageError(f"{where}: {err}") from None
            events.append(ScriptEvent("key", frame, time, key=key, mods=mods, at=at))
        elif kind == "drag":
            events.append(ScriptEvent("drag", frame, time, delta=_pair(item["drag"], f"{where}: drag"),
                                      button=button, at=at))
        elif kind == "click":
            if at is not None:
                raise UsageError(f"{where}: a click names its pixel: {{\"click\": [x, y]}}, no 'at'")
            events.append(ScriptEvent("click", frame, time, button=button,
                                      at=_pair(item["click"], f"{where}: click")))
        else:
            events.append(ScriptEvent("scroll", frame, time, delta=(0.0, _number(item["scroll"], where)),
                                      at=at))
    order = {id(e): i for i, e in enumerate(events)}
    return sorted(events, key=lambda e: (e.frame is None, e.frame if e.frame is not None else e.time,
                                         order[id(e)]))


def load_script(path: str, known_keys) -> list[ScriptEvent]:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as err:
        raise UsageError(f"--script {path}: {err.strerror or err}") from None
    except ValueError as err:
        raise UsageError(f"--script {path}: not JSON: {err}") from None
    return parse_script(data, known_keys)


class ScriptPlayer:
    """Hands out the events that are due; frame events and time events are kept apart so a
    stalled frame counter (on-demand mode) does not hold back the timed ones."""

    def __init__(self, events):
        self.frame_events = [e for e in events if e.frame is not None]
        self.time_events = sorted((e for e in events if e.frame is None), key=lambda e: e.time)

    def due(self, frames_drawn: int, elapsed_s: float) -> list[ScriptEvent]:
        out = []
        while self.frame_events and self.frame_events[0].due(frames_drawn, elapsed_s):
            out.append(self.frame_events.pop(0))
        while self.time_events and self.time_events[0].due(frames_drawn, elapsed_s):
            out.append(self.time_events.pop(0))
        return out

    @property
    def next_time(self) -> float | None:
        return self.time_events[0].time if self.time_events else None

    def __len__(self) -> int:
        return len(self.frame_events) + len(self.time_events)
