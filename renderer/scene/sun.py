"""Sun position for the terrain's light: the original's suncalc port and a truncated NREL SPA.

    instants: aware datetimes, ISO text, or naive ones + tz (zone name / UTC offset)
        '-- utc_seconds(when, tz)  ->  float64 seconds since 1970 UTC (UTC taken as UT1)
              |-- suncalc_angles(t, lat, lon)   the original's port: no refraction, no parallax
              '-- spa_angles(t, lat, lon, ...)  NREL SPA, series truncated (1e-5 deg vs full SPA)
                    '-> SunPosition(azimuth, zenith, refraction): geometric + apparent kept apart
                          '-- light_direction(az, zenith) -> shared_config.sun_light_dir

Angles in degrees; azimuth clockwise from north; world x = east, y = north, z = up.
``sun_position`` defaults to SPA (``DEFAULT_ALGORITHM``: the accurate one, measured in
benchmarks/sun_bench.py); ``algorithm="suncalc"`` reproduces the original's sun.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone, tzinfo
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np

from shaderkit.errors import UsageError

ALGORITHMS = ("suncalc", "spa")
DEFAULT_ALGORITHM = "spa"
_OFFSET = re.compile(r"(?:UTC)?([+-])(\d{2}):?(\d{2})?\Z")
_CHUNK = 16384  # instants per series evaluation: bounds the (terms x instants) temporaries


# --- time -------------------------------------------------------------------------------

def resolve_zone(tz) -> tzinfo:
    """A tzinfo from a zone name ('Europe/Vienna'), 'UTC'/'Z', '+01:00', a timedelta or a tzinfo."""
    if isinstance(tz, tzinfo):
        return tz
    if isinstance(tz, timedelta):
        return timezone(tz)
    if not isinstance(tz, str):
        raise UsageError(f"time zone must be a name, a '+HH:MM' offset or a tzinfo, got {tz!r}")
    if tz in ("UTC", "Z"):
        return timezone.utc
    m = _OFFSET.match(tz)
    if m:
        minutes = int(m[2]) * 60 + int(m[3] or 0)
        if minutes >= 24 * 60:
            raise UsageError(f"UTC offset {tz!r} is not below 24 hours")
        return timezone(timedelta(minutes=minutes if m[1] == "+" else -minutes))
    try:
        return ZoneInfo(tz)
    except (ZoneInfoNotFoundError, ValueError):
        raise UsageError(f"unknown time zone {tz!r} (want an IANA name such as "
                         f"'Europe/Vienna', 'UTC' or an offset such as '+01:00')") from None


def localize(naive: datetime, zone: tzinfo) -> datetime:
    """``naive`` wall-clock time in ``zone``; a time that a clock change skips or repeats is an error."""
    if isinstance(zone, timezone):
        return naive.replace(tzinfo=zone)
    first, second = naive.replace(tzinfo=zone, fold=0), naive.replace(tzinfo=zone, fold=1)
    if first.utcoffset() == second.utcoffset():
        return first
    if first.astimezone(timezone.utc).astimezone(zone).replace(tzinfo=None) != naive:
        raise UsageError(f"{naive.isoformat()} does not exist in {zone} (the clock skips it)")
    raise UsageError(f"{naive.isoformat()} is ambiguous in {zone} (the clock repeats it): "
                     f"give a UTC offset instead")


def parse_time(text: str, tz=None) -> datetime:
    """An aware datetime from ISO text; text without an offset needs ``tz`` (never a guess)."""
    try:
        value = datetime.fromisoformat(text.strip())
    except (ValueError, AttributeError):
        raise UsageError(f"cannot read {text!r} as an ISO 8601 time "
                         f"(e.g. 2023-11-20T09:00:00+01:00)") from None
    return _aware(value, tz)


def _aware(value: datetime, tz) -> datetime:
    if value.tzinfo is not None and value.utcoffset() is not None:
        if tz is not None:
            raise UsageError(f"{value.isoformat()} already has a UTC offset; give no time zone too")
        return value
    if tz is None:
        raise UsageError(f"{value.isoformat()} has no time zone: give a zone name or UTC offset")
    return localize(value.replace(tzinfo=None), resolve_zone(tz))


def utc_seconds(when, tz=None) -> np.ndarray:
    """Seconds since 1970-01-01 UTC as float64, shaped like ``when``.

    ``when``: a datetime or ISO string, a sequence of them, or numpy datetime64 values.
    Naive values (and all datetime64, which carry no zone) are wall-clock times in ``tz``;
    fixed offsets are vectorised, zone names convert per element (clock changes differ).
    """
    if isinstance(when, np.datetime64) or (isinstance(when, np.ndarray) and when.dtype.kind == "M"):
        if tz is None:
            raise UsageError("numpy datetime64 carries no time zone: pass tz ('UTC', an offset "
                             "or a zone name)")
        micros = np.asarray(when).astype("datetime64[us]")
        if np.isnat(micros).any():
            raise UsageError("NaT among the instants")
        zone = resolve_zone(tz)
        local = micros.astype(np.int64) / 1e6
        offset = zone.utcoffset(None) if isinstance(zone, timezone) else None
        if offset is not None:
            return local - offset.total_seconds()
        walls = micros.astype(object)  # datetime.datetime per element
        return np.vectorize(lambda w: localize(w, zone).timestamp(), otypes=[np.float64])(walls)
    if isinstance(when, (str, datetime)):
        return np.float64(_one_timestamp(when, tz))
    items = np.asarray(when, dtype=object)
    return np.vectorize(lambda v: _one_timestamp(v, tz), otypes=[np.float64])(items)


def _one_timestamp(value, tz) -> float:
    if isinstance(value, str):
        return parse_time(value, tz).timestamp()
    if isinstance(value, datetime):
        return _aware(value, tz).timestamp()
    raise UsageError(f"cannot read {value!r} as an instant (want datetime or ISO text)")


# --- the original's port of suncalc.js ----------------------------------------------------

def suncalc_angles(t, lat, lon) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, zenith) in degrees as the original computes them (geometric, geocentric)."""
    rad = np.pi / 180
    d = np.asarray(t, np.float64) / 86400.0 - 0.5 + 2440588 - 2451545  # days since J2000
    e = rad * 23.4397  # obliquity, fixed
    m = rad * (357.5291 + 0.98560028 * d)
    c = rad * (1.9148 * np.sin(m) + 0.02 * np.sin(2 * m) + 0.0003 * np.sin(3 * m))
    lam = m + c + rad * 102.9372 + np.pi
    dec = np.arcsin(np.sin(e) * np.sin(lam))
    ra = np.arctan2(np.sin(lam) * np.cos(e), np.cos(lam))
    h = rad * (280.16 + 360.9856235 * d) + rad * np.asarray(lon) - ra
    phi = rad * np.asarray(lat)
    az = np.arctan2(np.sin(h), np.cos(h) * np.sin(phi) - np.tan(dec) * np.cos(phi))
    alt = np.arcsin(np.sin(phi) * np.sin(dec) + np.cos(phi) * np.cos(dec) * np.cos(h))
    # suncalc measures azimuth from south towards west; the original adds 180 deg.
    return (np.degrees(az) + 180.0) % 360.0, 90.0 - np.degrees(alt)


# --- NREL SPA (Reda & Andreas 2004), periodic terms truncated -----------------------------
# Kept: every L0 term and the leading L1..L4, B, R and nutation terms.  Against the full
# series over 2000-2050 the dropped terms move the direction by <= 1.1e-5 deg (SPA's own
# uncertainty is 3e-4 deg); they were chosen by measuring, see tests/renderer/test_sun.py.

def _table(text: str, width: int = 3) -> np.ndarray:
    return np.array(text.split(), np.float64).reshape(-1, width)


_L = [_table("""
    175347046 0 0   3341656 4.6692568 6283.07585   34894 4.6261 12566.1517   3497 2.7441 5753.3849
    3418 2.8289 3.5231   3136 3.6277 77713.7715   2676 4.4181 7860.4194   2343 6.1352 3930.2097
    1324 0.7425 11506.7698   1273 2.0371 529.691   1199 1.1096 1577.3435   990 5.233 5884.927
    902 2.045 26.298   857 3.508 398.149   780 1.179 5223.694   753 2.533 5507.553
    505 4.583 18849.228   492 4.205 775.523   357 2.92 0.067   317 5.849 11790.629
    284 1.899 796.298   271 0.315 10977.079   243 0.345 5486.778   206 4.806 2544.314
    205 1.869 5573.143   202 2.458 6069.777   156 0.833 213.299   132 3.411 2942.463
    126 1.083 20.775   115 0.645 0.98   103 0.636 4694.003   102 0.976 15720.839
    102 4.267 7.114   99 6.21 2146.17   98 0.68 155.42   86 5.98 161000.69
    85 1.3 6275.96   85 3.67 71430.7   80 1.81 17260.15   79 3.04 12036.46
    75 1.76 5088.63   74 3.5 3154.69   74 4.68 801.82   70 0.83 9437.76
    62 3.98 8827.39   61 1.82 7084.9   57 2.78 6286.6   56 4.39 14143.5
    56 3.47 6279.55   52 0.19 12139.55   52 1.33 1748.02   51 0.28 5856.48
    49 0.49 1194.45   41 5.37 8429.24   41 2.4 19651.05   39 6.17 10447.39
    37 6.04 10213.29   37 2.57 1059.38   36 1.71 2352.87   36 1.78 6812.77
    33 0.59 17789.85   30 0.44 83996.85   30 2.74 1349.87   25 3.16 4690.48"""), _table("""
    628331966747 0 0   206059 2.678235 6283.07585   4303 2.6351 12566.1517   425 1.59 3.523
    119 5.796 26.298   109 2.966 1577.344   93 2.59 18849.23   72 1.14 529.69
    68 1.87 398.15   67 4.41 5507.55"""), _table("""
    52919 0 0   8720 1.0721 6283.0758   309 0.867 12566.152"""),
    _table("289 5.844 6283.076"), _table("114 3.142 0")]
_B = [_table("""280 3.199 84334.662   102 5.422 5507.553   80 3.88 5223.69   44 3.7 2352.87
    32 4 1577.34"""), _table("9 3.9 5507.55   6 1.73 5223.69")]
_R = [_table("""100013989 0 0   1670700 3.0984635 6283.07585   13956 3.05525 12566.1517
    3084 5.1985 77713.7715   1628 1.1739 5753.3849"""),
      _table("103019 1.10749 6283.07585   1721 1.0644 12566.1517"), _table("4359 5.7846 6283.0758")]
# Nutation: multipliers of the five fundamental arguments, then a, b, c, d (0.0001 arcsec).
_NUTATION = _table("""
    0 0 0 0 1   -171996 -174.2 92025 8.9      -2 0 0 2 2   -13187 -1.6 5736 -3.1
    0 0 0 2 2   -2274 -0.2 977 -0.5           0 0 0 0 2   2062 0.2 -895 0.5
    0 1 0 0 0   1426 -3.4 54 -0.1             0 0 1 0 0   712 0.1 -7 0
    -2 1 0 2 2   -517 1.2 224 -0.6            0 0 0 2 1   -386 -0.4 200 0
    0 0 1 2 2   -301 0 129 -0.1               -2 -1 0 2 2   217 -0.5 -95 0.3""", 9)
_FUNDAMENTAL = np.array([  # mean elongation of the moon, anomalies of sun and moon, ...
    (297.85036, 445267.111480, -0.0019142, 1 / 189474),
    (357.52772, 35999.050340, -0.0001603, -1 / 300000),
    (134.96298, 477198.867398, 0.0086972, 1 / 56250),
    (93.27191, 483202.017538, -0.0036825, 1 / 327270),
    (125.04452, -1934.136261, 0.0020708, 1 / 450000)])


def delta_t_seconds(t) -> np.ndarray:
    """TT - UT from the Espenak-Meeus polynomials (1986-2150; a parabola outside)."""
    year = 1970.0 + np.asarray(t, np.float64) / 31556952.0
    y = year - 2000.0
    u = (year - 1820.0) / 100.0
    return np.select(
        [(year >= 1986) & (year < 2005), (year >= 2005) & (year < 2050), (year >= 2050) & (year < 2150)],
        [63.86 + 0.3345 * y - 0.060374 * y**2 + 0.0017275 * y**3 + 0.000651814 * y**4
         + 0.00002373599 * y**5, 62.92 + 0.32217 * y + 0.005589 * y**2,
         -20 + 32 * u**2 - 0.5628 * (2150 - year)],
        -20 + 32 * u**2)


def _series(tables: list[np.ndarray], x: np.ndarray) -> np.ndarray:
    total = np.zeros_like(x)
    for power, tab in enumerate(tables):
        terms = tab[:, :1] * np.cos(tab[:, 1:2] + tab[:, 2:3] * x)
        total += terms.sum(axis=0) * x**power
    return total / 1e8


def spa_angles(t, lat, lon, altitude=0.0, delta_t=None) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, zenith) in degrees, topocentric and geometric (no refraction), per NREL SPA."""
    t, lat, lon, altitude = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (t, lat, lon, altitude)))
    dt = delta_t_seconds(t) if delta_t is None else np.broadcast_to(np.asarray(delta_t, np.float64), t.shape)
    flat = [a.ravel() for a in (t, lat, lon, altitude, dt)]
    az, zen = np.empty(t.size), np.empty(t.size)
    for start in range(0, t.size, _CHUNK):
        part = slice(start, start + _CHUNK)
        az[part], zen[part] = _spa_chunk(*(a[part] for a in flat))
    return az.reshape(t.shape), zen.reshape(t.shape)


def _spa_chunk(t, lat, lon, altitude, dt):
    jd = t / 86400.0 + 2440587.5
    jc = (jd - 2451545.0) / 36525.0
    jce = (jd + dt / 86400.0 - 2451545.0) / 36525.0
    jme = jce / 10.0
    lon_helio = np.degrees(_series(_L, jme))
    beta = -np.degrees(_series(_B, jme))
    dist = _series(_R, jme)  # AU
    powers = np.stack([np.ones_like(jce), jce, jce**2, jce**3])
    args = np.radians(_NUTATION[:, :5] @ (_FUNDAMENTAL @ powers))
    a, b, c, d = (_NUTATION[:, k:k + 1] for k in range(5, 9))
    dpsi = ((a + b * jce) * np.sin(args)).sum(axis=0) / 36e6
    deps = ((c + d * jce) * np.cos(args)).sum(axis=0) / 36e6
    u = jme / 10.0
    eps0 = 84381.448 - 4680.93 * u - 1.55 * u**2 + 1999.25 * u**3 - 51.38 * u**4 - 249.67 * u**5
    eps = np.radians(eps0 / 3600.0 + deps)
    lam = np.radians(lon_helio + 180.0 + dpsi - 20.4898 / (3600.0 * dist))  # + aberration
    nu = (280.46061837 + 360.98564736629 * (jd - 2451545.0) + 0.000387933 * jc**2
          - jc**3 / 38710000.0 + dpsi * np.cos(eps))
    beta = np.radians(beta)
    alpha = np.arctan2(np.sin(lam) * np.cos(eps) - np.tan(beta) * np.sin(eps), np.cos(lam))
    delta = np.arcsin(np.sin(beta) * np.cos(eps) + np.cos(beta) * np.sin(eps) * np.sin(lam))
    h = np.radians(nu + lon) - alpha
    # Parallax of the observer on the ellipsoid (up to 0.0024 deg).
    phi = np.radians(lat)
    xi = np.radians(8.794 / (3600.0 * dist))
    w = np.arctan(0.99664719 * np.tan(phi))
    x = np.cos(w) + altitude / 6378140.0 * np.cos(phi)
    y = 0.99664719 * np.sin(w) + altitude / 6378140.0 * np.sin(phi)
    denom = np.cos(delta) - x * np.sin(xi) * np.cos(h)
    dalpha = np.arctan2(-x * np.sin(xi) * np.sin(h), denom)
    delta_topo = np.arctan2((np.sin(delta) - y * np.sin(xi)) * np.cos(dalpha), denom)
    h_t = h - dalpha
    elev = np.arcsin(np.sin(phi) * np.sin(delta_topo) + np.cos(phi) * np.cos(delta_topo) * np.cos(h_t))
    gamma = np.arctan2(np.sin(h_t), np.cos(h_t) * np.sin(phi) - np.tan(delta_topo) * np.cos(phi))
    return (np.degrees(gamma) + 180.0) % 360.0, 90.0 - np.degrees(elev)


# --- refraction, positions, light ---------------------------------------------------------

def refraction(elevation, pressure_hpa=1013.25, temperature_c=12.0) -> np.ndarray:
    """Degrees to add to a geometric elevation (SPA's formula, as pvlib applies it).

    Zero once the sun's upper limb is below the refracted horizon (-0.8334 deg).
    """
    e = np.asarray(elevation, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = (np.asarray(pressure_hpa) / 1010.0 * 283.0 / (273.0 + np.asarray(temperature_c))
                * 1.02 / (60.0 * np.tan(np.radians(e + 10.3 / (e + 5.11)))))
    return np.where(e >= -(0.26667 + 0.5667), corr, 0.0)


def light_direction(azimuth, zenith) -> np.ndarray:
    """Unit vectors (..., 3) the light travels along, exactly as the original derives them."""
    phi = np.radians(360.0 - np.asarray(azimuth, np.float64) - 270.0)
    theta = np.radians(np.asarray(zenith, np.float64))
    v = np.stack([-np.sin(theta) * np.cos(phi), -np.sin(theta) * np.sin(phi), -np.cos(theta)], -1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True, eq=False)
class SunPosition:
    """Angles in degrees; ``zenith`` is geometric, ``refraction`` lifts it to the apparent one."""

    azimuth: np.ndarray
    zenith: np.ndarray
    refraction: np.ndarray
    algorithm: str

    @property
    def elevation(self) -> np.ndarray:
        return 90.0 - self.zenith

    @property
    def apparent_zenith(self) -> np.ndarray:
        return self.zenith - self.refraction

    @property
    def apparent_elevation(self) -> np.ndarray:
        return self.elevation + self.refraction

    def light_dir(self, apparent: bool = False) -> np.ndarray:
        """(..., 3); the original uses the geometric zenith (``apparent=False``)."""
        return light_direction(self.azimuth, self.apparent_zenith if apparent else self.zenith)

    def sun_light_dir(self, apparent: bool = False) -> np.ndarray:
        """(..., 4) with w = 0: the value of ``shared_config.sun_light_dir``."""
        v = self.light_dir(apparent)
        return np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], -1)


def sun_position(when, lat, lon, *, tz=None, algorithm: str = DEFAULT_ALGORITHM, altitude=0.0,
                 pressure_hpa=1013.25, temperature_c=12.0, delta_t=None) -> SunPosition:
    """Sun angles for instants ``when`` (see ``utc_seconds``) at ``lat``/``lon`` (broadcast)."""
    if algorithm not in ALGORITHMS:
        raise UsageError(f"unknown sun algorithm {algorithm!r} (choose from {', '.join(ALGORITHMS)})")
    t = utc_seconds(when, tz)
    lat, lon = np.asarray(lat, np.float64), np.asarray(lon, np.float64)
    for name, v, limit in (("latitude", lat, 90.0), ("longitude", lon, 180.0)):
        if not (np.isfinite(v).all() and (np.abs(v) <= limit).all()):
            raise UsageError(f"{name} must lie in [-{limit:g}, {limit:g}] degrees, got {v}")
    if not np.isfinite(np.asarray(altitude, np.float64)).all():
        raise UsageError(f"altitude must be finite, got {altitude}")
    pressure, temp = np.asarray(pressure_hpa, np.float64), np.asarray(temperature_c, np.float64)
    if not (np.isfinite(pressure * temp).all() and (pressure > 0).all() and (temp > -273.15).all()):
        raise UsageError(f"need pressure > 0 hPa and temperature > -273.15 C, got {pressure}, {temp}")
    if algorithm == "suncalc":
        az, zen = suncalc_angles(*np.broadcast_arrays(t, lat, lon))
    else:
        az, zen = spa_angles(t, lat, lon, altitude, delta_t)
    return SunPosition(az, zen, refraction(90.0 - zen, pressure, temp), algorithm)


def sun_report(instant: datetime, lat: float, lon: float, **options) -> dict:
    """What ``cli.py sun`` prints: the instant (UTC and local), angles and light directions, as
    plain JSON values; ``options`` as for ``sun_position`` (algorithm, altitude, ...)."""
    pos = sun_position(instant, lat, lon, **options)
    return {"utc": instant.astimezone(timezone.utc).isoformat().replace("+00:00", "Z"),
            "local": instant.isoformat(), "lat": lat, "lon": lon,
            "algorithm": pos.algorithm, "azimuth_deg": float(pos.azimuth),
            "zenith_deg": float(pos.zenith), "apparent_zenith_deg": float(pos.apparent_zenith),
            "elevation_deg": float(pos.elevation),
            "apparent_elevation_deg": float(pos.apparent_elevation),
            "refraction_deg": float(pos.refraction),
            "light_dir": pos.light_dir().tolist(), "light_dir_apparent": pos.light_dir(True).tolist()}
