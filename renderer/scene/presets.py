"""Camera presets: the original's (REFERENCE.md section 9) and three for the embedded Jacksboro DEM.

Each preset names a point (lat, lon, alt in true metres; alt -> world z with 1/cos(lat)) and
camera / look-at offsets from it in world units.  ``weichtalhaus`` is given as two points.
Each also names its region (``REGIONS``): where it is, which data covers it, and the default
time of day for the sun (local time of the region) that casts visible shadows in its views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

from .camera import DEFAULT_VIEWPORT, Camera

_GROSSGLOCKNER = (47.07386676653372, 12.694470292406267, 3798.0)
_STEPHANSDOM = (48.20851144787232, 16.373082444395656, 171.28)


@dataclass(frozen=True)
class Region:
    """Where presets are, which data covers them, and their default sun time (local)."""

    title: str
    data_hint: str  # how to get data that covers it, for error messages
    zone: str  # IANA zone of the region's local time
    default_date: str  # ISO local time: a low sun that casts visible shadows in the views
    bounds: tuple[float, float, float, float]  # lon/lat (west, south, east, north) the data must cover


REGIONS: dict[str, Region] = {
    "austria": Region("Austria (Eastern Alps)",
                      "--dem ../shared/data/austria_dem_wgs84.tif in this repository, or any DEM (or "
                      "--tiles) covering it",
                      "Europe/Vienna", "2023-11-20T09:00",  # the report's benchmark date and time
                      (9.5, 46.3, 17.2, 49.1)),
    "jacksboro": Region("Jacksboro fault, Tennessee (the embedded DEM)",
                        "no --dem / --tiles (the embedded default DEM, matplotlib's Jacksboro fault)",
                        "America/New_York", "2023-11-20T08:15",
                        (-84.41375, 36.44625, -84.0779167, 36.7329167)),
}


@dataclass(frozen=True)
class CameraPreset:
    point: tuple[float, float, float]  # lat, lon, alt (m)
    camera_offset: tuple[float, float, float]  # world units from the point
    look_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    look_point: tuple[float, float, float] | None = None  # (lat, lon, alt): overrides point + look_offset
    note: str = ""
    region: str = "austria"

    @property
    def region_info(self) -> Region:
        return REGIONS[self.region]

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """(camera position, look-at point) in world metres."""
        centre = lat_lon_alt_to_world(*self.point)
        position = centre + np.asarray(self.camera_offset, dtype=np.float64)
        if self.look_point is not None:
            return position, lat_lon_alt_to_world(*self.look_point)
        return position, centre + np.asarray(self.look_offset, dtype=np.float64)


PRESETS: dict[str, CameraPreset] = {
    "grossglockner": CameraPreset(_GROSSGLOCKNER, (-300.0, -400.0, 100.0), (0.0, 0.0, -100.0),
                                  note="benchmark view 1 of the report"),
    "grossglockner_shadow": CameraPreset(_GROSSGLOCKNER, (1800.0, 400.0, 650.0)),
    "grossglockner_topdown": CameraPreset(_GROSSGLOCKNER, (0.0, 0.0, 3000.0),
                                          note="straight down: the up vector falls back to north"),
    "hochgrubach_spitze": CameraPreset((47.5587933, 12.3450985, 2277.0), (0.0, -500.0, 500.0)),
    "karwendel": CameraPreset((47.416665, 11.4666648, 2000.0), (5000.0, 2000.0, 1000.0), (0.0, 0.0, -100.0),
                              note="benchmark view 2 of the report"),
    "schneeberg": CameraPreset((47.767163598, 15.804663448, 2076.0), (2500.0, -100.0, 100.0), (0.0, 0.0, -100.0)),
    "stephansdom": CameraPreset(_STEPHANSDOM, (0.0, -500.0, 500.0)),
    "stephansdom_closeup": CameraPreset(_STEPHANSDOM, (0.0, -100.0, 100.0)),
    "weichtalhaus": CameraPreset((47.74562, 15.75643, 1400.0), (0.0, 0.0, 0.0),
                                 look_point=(47.74977, 15.77830, 1000.0)),
    "wien": CameraPreset(_STEPHANSDOM, (10000.0, 2000.0, 1000.0)),
    # Not in the original: the embedded default DEM (matplotlib's Jacksboro fault, Tennessee).
    # From the south-west over the plateau, looking at the junction of the NW-SE fault and the
    # NE-running Pine Mountain ridge, so both and most of the 30 x 32 km DEM are in view.
    "jacksboro": CameraPreset((36.616, -84.226, 450.0), (-9000.0, -13000.0, 4500.0),
                              note="embedded default DEM", region="jacksboro"),
    # The Pine Mountain escarpment from the valley to its south-east: ~500 m of relief over 3 km.
    "jacksboro_escarpment": CameraPreset((36.50, -84.215, 700.0), (4500.0, -5000.0, 900.0),
                                         (0.0, 0.0, -300.0), note="the escarpment from the south-east",
                                         region="jacksboro"),
    # Over the DEM's highest ground (1076 m, south-west), looking north-east along the ridges.
    "jacksboro_ridge": CameraPreset((36.56, -84.20, 500.0), (-5000.0, -9500.0, 1800.0),
                                    note="the high ground and the fault from the south-west",
                                    region="jacksboro"),
}

DEFAULT_PRESET = "jacksboro"


def preset_names() -> list[str]:
    return sorted(PRESETS)


def presets_by_region() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for name in preset_names():
        out.setdefault(PRESETS[name].region, []).append(name)
    return out


def presets_help() -> str:
    """'region: name, name; region: ...' for --help."""
    return "; ".join(f"{REGIONS[r].title}: {', '.join(names)}" for r, names in presets_by_region().items())


def preset(name: str) -> CameraPreset:
    try:
        return PRESETS[name]
    except KeyError:
        raise UsageError(f"unknown camera preset {name!r}; valid presets: {', '.join(preset_names())}") from None


def preset_camera(name: str, viewport=DEFAULT_VIEWPORT, **kwargs) -> Camera:
    """The named preset as a Camera (fov 60, near 1, far 1e6 unless given)."""
    position, target = preset(name).world()
    return Camera(position, target, viewport, **kwargs)
