"""``render --url QUERY``: a web-build URL scene state (``scene.urlstate``) applied to a render.

- config: shared_config; the fields that select variants or passes become RenderSettings
  (overlay_mode, ssao_enabled, csm_enabled, height_lines_enabled as the original's lines, ...),
  the rest go to the UBO as they are.  The URL wins over the command line's flags.
- campos / lookat (true metres): a free camera; one of them alone keeps the other's role
  (campos alone keeps the view direction, lookat alone the position).
- date: wall-clock local time in the scene's zone (``--tz``, else the preset's region); the sun
  at the camera's lat/lon replaces config's sun_light_dir, as the web build recomputes it.
- quality: the permissible screen-space error 1 / quality px.
Every malformed value is a ``UrlStateError`` (a UsageError: exit 2) naming the key.
"""

from __future__ import annotations

import numpy as np

from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

from .camera import Camera
from .settings import RenderSettings
from .urlstate import UrlState, UrlStateError, decode_query

# shared_config field -> (RenderSettings field, conversion)
_SETTING_FIELDS = {
    "overlay_mode": ("overlay", int), "overlay_postshading_enabled": ("overlay_postshading", bool),
    "overlay_strength": ("overlay_strength", float), "normal_mode": ("normal_mode", int),
    "phong_enabled": ("phong", bool), "ssao_enabled": ("ssao", bool), "ssao_kernel": ("ssao_kernel", int),
    "ssao_blur_kernel_size": ("ssao_blur", int), "csm_enabled": ("csm", bool),
    "height_lines_enabled": ("height_lines", lambda v: 1 if v else 0),
    "sun_light_dir": ("sun_light_dir", tuple),
}


def settings_from_config(config: dict, base: RenderSettings) -> RenderSettings:
    changes = {field: convert(config[name]) for name, (field, convert) in _SETTING_FIELDS.items()}
    changes["curtain_mode"] = int(config["curtain_settings"][0])
    conf = {k: v for k, v in config.items() if k not in _SETTING_FIELDS}
    try:
        return base.replace(conf={**base.conf, **conf}, **changes)
    except UrlStateError:
        raise
    except (ValueError, TypeError) as err:  # UsageError included
        raise UrlStateError("config", str(err)) from None


def camera_from_points(state: UrlState, camera: Camera) -> Camera:
    if state.campos is None and state.lookat is None:
        return camera
    eye = camera.position if state.campos is None else lat_lon_alt_to_world(*state.campos)
    if state.lookat is not None:
        target = lat_lon_alt_to_world(*state.lookat)
    else:
        target = eye + camera.forward * 1000.0  # the original's look-at distance
    if not np.linalg.norm(np.asarray(target) - np.asarray(eye)) > 0.0:
        raise UrlStateError("lookat", "coincides with campos")
    return Camera(eye, target, camera.viewport, camera.fov_deg, camera.near, camera.far)


def sun_for_date(state: UrlState, camera: Camera, zone: str) -> tuple[tuple, str]:
    from .sun import sun_position

    lat, lon, _ = (float(v) for v in camera.lat_lon_alt())
    aware = state.date.tzinfo is not None and state.date.utcoffset() is not None
    pos = sun_position(state.date, lat, lon, tz=None if aware else zone)
    note = (f"sun at {state.date.isoformat()} ({'' if aware else zone}): azimuth "
            f"{float(pos.azimuth):.2f} deg, elevation {float(pos.elevation):.2f} deg")
    return tuple(float(v) for v in pos.sun_light_dir()), note


def apply_url(query: str, camera: Camera, settings: RenderSettings, zone: str):
    """(camera, settings, notes) for the render, from a query string or whole URL."""
    if not isinstance(query, str) or not query.strip():
        raise UrlStateError("query", "empty; want e.g. 'campos=47.07_12.69_4000&quality=1'")
    state = decode_query(query.strip())
    notes = []
    if state.config is not None:
        settings = settings_from_config(state.config, settings)
        notes.append("config applied")
    camera = camera_from_points(state, camera)
    if state.date is not None:
        sun, note = sun_for_date(state, camera, zone)
        settings = settings.replace(sun_light_dir=sun)
        notes.append(note)
    if state.quality is not None:
        try:
            settings = settings.replace(quality=state.quality)
        except ValueError as err:
            raise UrlStateError("quality", str(err)) from None
    return camera, settings, notes
