"""What the viewer's panel and hotkeys change, apart from the camera: overlay, effect sets, quality,
date and time of day; and the settings a frame gets from it.  CPU only (no GL, no window).

The effects are the manifest's variant sets (``shaders/programs.toml`` [sets], as ``render
--ssao fixed`` takes them; ``Choices`` holds the viewer's manifest's, replaced when it is
edited): a frame's settings are the base settings with every field any set touches put back
to its default, then the chosen set of each group applied.  The sun follows
the date and time of day at the camera's latitude and longitude (``scene.sun``); without a
date it is the settings' own light (the UBO default, ``--date`` or ``--url``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from zoneinfo import ZoneInfo

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.scene.settings import (
    AXIS_FIELDS,
    OVERLAY_NAMES,
    OVERLAYS,
    RenderSettings,
    scene_model,
)

GROUPS = ("ssao", "shadows", "height_lines")
QUALITIES = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0)
OVERLAY_ORDER = tuple(OVERLAYS.values())
STEP_MINUTES = 30


class Choices:
    """What the manifest offers the panel and the hotkeys: each group's variant sets and the
    overlays (OVERLAY_MODE's values).  The viewer makes a new one when programs.toml changes."""

    def __init__(self, scenes=None):
        self.scenes = scenes if scenes is not None else scene_model()
        axis = self.scenes.axes.get("OVERLAY_MODE")
        self.overlays = tuple(o for o in OVERLAY_ORDER if axis is None or o in axis.values)

    def sets(self, group: str) -> tuple[str, ...]:
        return tuple(s.name for s in self.scenes.sets.values() if s.group == group)

    def set_fields(self, group: str, name: str) -> dict:
        """A variant set as RenderSettings field values: its axes, then its runtime parameters."""
        chosen = self.scenes.sets.get(f"{group}.{name}")
        if chosen is None:
            raise UsageError(f"unknown {group} set {name!r}; valid: {', '.join(self.sets(group))}")
        fields = {AXIS_FIELDS[a][0]: AXIS_FIELDS[a][2](v) for a, v in chosen.values if a in AXIS_FIELDS}
        fields.update(chosen.runtime)
        return fields

    def as_json(self) -> dict:
        return {**{group: list(self.sets(group)) for group in GROUPS}, "overlays": list(self.overlays)}


def _effect_fields(choices: Choices) -> set[str]:
    return {f for g in GROUPS for n in choices.sets(g) for f in choices.set_fields(g, n)}


def strip_effects(settings: RenderSettings, choices: Choices | None = None) -> RenderSettings:
    """``settings`` with every field a variant set can change at its default."""
    defaults = {f.name: f.default for f in dataclasses.fields(RenderSettings)
                if f.default is not dataclasses.MISSING}
    fields = _effect_fields(choices or Choices())
    return settings.replace(**{name: defaults[name] for name in fields if name in defaults})


@dataclass
class ViewState:
    overlay: int = 0
    ssao: str | None = None             # a set name of group "ssao", or None (off)
    shadows: str | None = None
    height_lines: str | None = None
    quality: float = 0.5
    day: date | None = None             # None: the settings' own light
    minutes: int = 12 * 60              # local time of day, in ``zone``
    zone: str = "Europe/Vienna"

    # -- overlays ------------------------------------------------------------------------------
    def cycle_overlay(self, step: int, order: tuple = OVERLAY_ORDER) -> None:
        i = order.index(self.overlay) if self.overlay in order else 0
        self.overlay = order[(i + step) % len(order)]

    @property
    def overlay_name(self) -> str:
        return OVERLAY_NAMES[self.overlay]

    # -- time ----------------------------------------------------------------------------------
    def when(self) -> datetime | None:
        if self.day is None:
            return None
        return datetime(self.day.year, self.day.month, self.day.day, tzinfo=ZoneInfo(self.zone)) \
            + timedelta(minutes=self.minutes)

    def set_when(self, when: datetime) -> None:
        local = when.astimezone(ZoneInfo(self.zone))
        self.day = local.date()
        self.minutes = local.hour * 60 + local.minute

    def step_time(self, steps: int) -> None:
        if self.day is None:
            self.day = date(2024, 6, 21)
        total = self.minutes + steps * STEP_MINUTES
        self.day += timedelta(days=total // (24 * 60))
        self.minutes = total % (24 * 60)

    def step_day(self, days: int) -> None:
        self.day = (self.day or date(2024, 6, 21)) + timedelta(days=days)

    def time_label(self) -> str:
        if self.day is None:
            return "as given (fixed light)"
        return f"{self.day.isoformat()} {self.minutes // 60:02d}:{self.minutes % 60:02d} {self.zone}"

    # -- the frame's settings --------------------------------------------------------------------
    def settings(self, base: RenderSettings, sun_at=None, choices: Choices | None = None) -> RenderSettings:
        """``base`` (effects stripped) with this state; ``sun_at(when) -> light dir`` for a date;
        ``choices``: the manifest's sets (default: the shipped manifest's)."""
        choices = choices or Choices()
        effects = {}
        for group in GROUPS:
            name = getattr(self, group)
            if name is not None:
                effects.update(choices.set_fields(group, name))
        settings = base.replace(quality=self.quality, **effects).for_overlay(self.overlay)
        when = self.when()
        if when is not None and sun_at is not None:
            settings = settings.replace(sun_light_dir=sun_at(when))
        return settings


@dataclass
class Row:
    name: str
    label: str


ROWS = (Row("time", "time of day"), Row("day", "date"), Row("ssao", "AO"), Row("shadows", "shadows"),
        Row("height_lines", "height lines"), Row("quality", "quality"), Row("overlay", "overlay"))


class Panel:
    """The parameter panel's keyboard rows: Up/Down picks a row, Left/Right changes its value
    (keys only while the panel is shown; Tab shows and hides it; ``panel_ui`` draws it)."""

    def __init__(self, state: ViewState, choices: Choices | None = None):
        self.state = state
        self.choices = choices or Choices()
        self.row = 0
        self.visible = False

    def move(self, step: int) -> None:
        self.row = (self.row + step) % len(ROWS)

    def change(self, step: int) -> None:
        s, name = self.state, ROWS[self.row].name
        if name == "time":
            s.step_time(step)
        elif name == "day":
            s.step_day(step)
        elif name in GROUPS:
            choices = (None,) + self.choices.sets(name)
            current = getattr(s, name)
            i = choices.index(current) if current in choices else 0
            setattr(s, name, choices[(i + step) % len(choices)])
        elif name == "quality":
            values = sorted(set(QUALITIES) | {s.quality})
            i = values.index(s.quality)
            s.quality = values[min(max(i + step, 0), len(values) - 1)]
        elif name == "overlay":
            s.cycle_overlay(step, self.choices.overlays)
