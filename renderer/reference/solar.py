"""The sun's reference: pvlib's NREL SPA, the random cases scene.sun is judged on, the error metric.

Used by tests/renderer/test_sun.py and ``bench sun`` / ``bench scene``; pvlib is a test extra,
imported only by ``pvlib_reference``.
"""

from __future__ import annotations

import numpy as np

from shaderkit.renderer.scene.sun import light_direction

T_2000 = 946684800.0   # 2000-01-01T00:00Z
T_2051 = 2556144000.0  # 2051-01-01T00:00Z


def random_cases(n: int, seed: int = 0, t0: float = T_2000, t1: float = T_2051):
    """(unix seconds, lat, lon) arrays; latitudes uniform on the sphere, poles included."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(t0, t1, n)
    lat = np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, n)))
    lon = rng.uniform(-180.0, 180.0, n)
    return t, lat, lon


def direction_error_deg(az_a, zen_a, az_b, zen_b) -> np.ndarray:
    """Angle between two sun directions (robust near 0, unlike arccos of a dot product)."""
    a, b = light_direction(az_a, zen_a), light_direction(az_b, zen_b)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, (a * b).sum(-1)))


def pvlib_reference(t, lat, lon, delta_t, altitude=0.0, pressure_hpa=1013.25, temperature_c=12.0):
    """pvlib spa_python's DataFrame for unix seconds ``t`` (vectorised over places too)."""
    import pandas as pd
    from pvlib.solarposition import spa_python

    times = pd.DatetimeIndex(pd.to_datetime(np.asarray(t), unit="s", utc=True))
    return spa_python(times, lat, lon, altitude=altitude, pressure=pressure_hpa * 100.0,
                      temperature=temperature_c, delta_t=delta_t, how="numpy")
