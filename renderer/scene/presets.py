"""Camera presets: the original's (REFERENCE.md section 9) and one for the embedded Jacksboro DEM.

Each preset names a point (lat, lon, alt in true metres; alt -> world z with 1/cos(lat)) and
camera / look-at offsets from it in world units.  ``weichtalhaus`` is given as two points.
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
class CameraPreset:
    point: tuple[float, float, float]  # lat, lon, alt (m)
    camera_offset: tuple[float, float, float]  # world units from the point
    look_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    look_point: tuple[float, float, float] | None = None  # (lat, lon, alt): overrides point + look_offset
    note: str = ""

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
                              note="embedded default DEM"),
}

DEFAULT_PRESET = "jacksboro"


def preset_names() -> list[str]:
    return sorted(PRESETS)


def preset(name: str) -> CameraPreset:
    try:
        return PRESETS[name]
    except KeyError:
        raise UsageError(f"unknown camera preset {name!r}; valid presets: {', '.join(preset_names())}") from None


def preset_camera(name: str, viewport=DEFAULT_VIEWPORT, **kwargs) -> Camera:
    """The named preset as a Camera (fov 60, near 1, far 1e6 unless given)."""
    position, target = preset(name).world()
    return Camera(position, target, viewport, **kwargs)
