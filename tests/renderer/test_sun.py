"""Sun position: the original's test vector, and differential tests against pvlib's NREL SPA."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from datetime import datetime, timedelta, timezone
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pytest

from shaderkit.cli.scene import sun_main
from shaderkit.errors import UsageError
from shaderkit.renderer.reference.solar import (
    T_2000,
    T_2051,
    direction_error_deg,
    pvlib_reference,
    random_cases,
)
from shaderkit.renderer.scene import sun
from shaderkit.renderer.scene.sun import (
    delta_t_seconds,
    light_direction,
    parse_time,
    spa_angles,
    sun_position,
    suncalc_angles,
    utc_seconds,
)
from shaderkit.renderer.scene.ubo_blocks import SHARED_CONFIG

ROOT = Path(__file__).resolve().parents[2]
GLOCKNER = (47.07386676653372, 12.694470292406267)
SPA_MAX_DEG = 3e-5       # measured 1.05e-5 over 2000-2050; SPA itself claims 3e-4
SUNCALC_MAX_DEG = 0.355  # REFERENCE.md section 8


@pytest.fixture(scope="module")
def pvlib_spa():
    """pvlib spa_python for unix seconds (geometric/apparent zenith, azimuth): the reference."""
    try:
        import pvlib  # noqa: F401
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail("pvlib missing (a test extra; required when CI=true)", pytrace=False)
        pytest.skip("pvlib missing (pip install pvlib)")

    def reference(t, lat, lon, **kw):
        t, lat, lon = (np.ravel(a).astype(np.float64) for a in np.broadcast_arrays(t, lat, lon))
        df = pvlib_reference(t, lat, lon, delta_t_seconds(t), **kw)
        return {k: df[k].to_numpy() for k in ("azimuth", "zenith", "apparent_zenith")}
    return reference


def _spa_vs_pvlib(pvlib_spa, t, lat, lon):
    t, lat, lon = (np.ravel(a).astype(np.float64) for a in np.broadcast_arrays(t, lat, lon))
    ref = pvlib_spa(t, lat, lon)
    pos = sun_position(np.asarray(t * 1e6, "datetime64[us]"), lat, lon, tz="UTC", algorithm="spa")
    return pos, ref, direction_error_deg(pos.azimuth, pos.zenith, ref["azimuth"], ref["zenith"])


# --- the original's port ------------------------------------------------------------------

def test_suncalc_reproduces_the_original_test_vector():
    pos = sun_position(datetime(2023, 11, 20, 8, tzinfo=timezone.utc), *GLOCKNER, algorithm="suncalc")
    assert pos.algorithm == "suncalc"
    assert abs(pos.azimuth - 138.0903) < 1e-3 and abs(pos.zenith - 77.3945) < 1e-3


def test_local_time_with_zone_or_offset_is_the_same_instant():
    want = sun_position("2023-11-20T08:00:00Z", *GLOCKNER)
    for when, tz in (("2023-11-20T09:00:00", "Europe/Vienna"), ("2023-11-20T09:00:00", "+01:00"),
                     ("2023-11-20T09:00:00+01:00", None),
                     (datetime(2023, 11, 20, 9), ZoneInfo("Europe/Vienna")),
                     (datetime(2023, 11, 20, 9), timedelta(hours=1))):
        got = sun_position(when, *GLOCKNER, tz=tz)
        assert got.azimuth == want.azimuth and got.zenith == want.zenith, (when, tz)


@pytest.mark.slow
def test_suncalc_error_against_spa_matches_the_reference_figures(pvlib_spa):
    t, lat, lon = random_cases(20000, seed=1)
    ref = pvlib_spa(t, lat, lon)
    err = direction_error_deg(*suncalc_angles(t, lat, lon), ref["azimuth"], ref["zenith"])
    assert 0.30 < err.max() <= SUNCALC_MAX_DEG + 1e-3
    assert 0.15 < err.mean() < 0.25


# --- the accurate algorithm against pvlib -------------------------------------------------

def test_spa_against_pvlib_over_random_instants_2000_2050(pvlib_spa):
    t, lat, lon = random_cases(30000, seed=2)
    pos, ref, err = _spa_vs_pvlib(pvlib_spa, t, lat, lon)
    print(f"spa vs pvlib: max {err.max():.2e} deg, mean {err.mean():.2e} deg")
    assert err.max() < SPA_MAX_DEG and err.mean() < SPA_MAX_DEG / 5
    assert err.max() < SUNCALC_MAX_DEG / 1000
    # apparent zeniths too, away from the refraction model's cut-off just below the horizon
    away = np.abs(90.0 - ref["zenith"] + 0.83337) > 1e-3
    app = direction_error_deg(pos.azimuth, pos.apparent_zenith, ref["azimuth"], ref["apparent_zenith"])
    assert app[away].max() < SPA_MAX_DEG


def test_spa_with_pvlib_default_delta_t_and_altitude(pvlib_spa):
    t, lat, lon = random_cases(2000, seed=3)
    df = pvlib_reference(t, lat, lon, 67.0, altitude=3798.0, pressure_hpa=640.0, temperature_c=-5.0)
    az, zen = spa_angles(t, lat, lon, altitude=3798.0, delta_t=67.0)
    assert direction_error_deg(az, zen, df["azimuth"].to_numpy(), df["zenith"].to_numpy()).max() < SPA_MAX_DEG
    refr = sun.refraction(90.0 - zen, 640.0, -5.0)
    assert np.allclose(refr, df["apparent_elevation"] - df["elevation"], atol=2e-5)


def test_polar_day_and_night(pvlib_spa):
    hours = np.arange(0, 24 * 3600, 1800.0)
    for day, lat, sign in (("2024-06-21", 78.22, 1), ("2024-12-21", 78.22, -1),
                           ("2024-06-21", -75.1, -1), ("2024-12-21", -89.99, 1)):
        t = utc_seconds(day + "T00:00:00Z") + hours
        pos, ref, err = _spa_vs_pvlib(pvlib_spa, t, lat, 15.6)
        assert (np.sign(pos.elevation) == sign).all(), (day, lat)
        assert err.max() < SPA_MAX_DEG
    for lat in (90.0, -90.0):  # azimuth is arbitrary at the pole; the direction is not
        t, _, lon = random_cases(500, seed=4)
        assert _spa_vs_pvlib(pvlib_spa, t, lat, lon)[2].max() < SPA_MAX_DEG


def test_near_horizon_apparent_and_geometric_stay_apart(pvlib_spa):
    t, lat, lon = random_cases(40000, seed=5)
    pos, ref, err = _spa_vs_pvlib(pvlib_spa, t, lat, lon)
    low = (pos.elevation > -0.8) & (pos.elevation < 2.0)
    assert low.sum() > 300 and err[low].max() < SPA_MAX_DEG
    refr = pos.refraction[low]
    assert refr.min() > 0.27 and refr.max() < 0.62  # 0.48 at 0 deg geometric, 0.57 at 0 apparent
    assert np.allclose(pos.apparent_elevation[low] - pos.elevation[low], refr)
    assert np.allclose(pos.apparent_zenith[low], ref["apparent_zenith"][low], atol=1e-4)
    tilt = direction_error_deg(pos.azimuth, pos.zenith, pos.azimuth, pos.apparent_zenith)
    assert np.allclose(tilt[low], refr)  # the apparent light direction is lifted by exactly that
    deep = pos.elevation < -1.0
    assert (pos.refraction[deep] == 0).all() and (pos.apparent_zenith[deep] == pos.zenith[deep]).all()


def test_near_zenith_compares_directions_not_azimuths(pvlib_spa):
    # The subsolar point: June solstice, 23.44 N, local noon; the zenith is below 0.1 deg.
    t = utc_seconds("2024-06-20T12:00:00Z") + np.linspace(-600.0, 600.0, 201)
    pos, ref, err = _spa_vs_pvlib(pvlib_spa, t, 23.44, 1.8)
    assert pos.zenith.min() < 0.1 and err.max() < SPA_MAX_DEG
    assert np.ptp(pos.azimuth) > 150  # the azimuth swings round; a per-azimuth test would be noise


def test_date_line(pvlib_spa):
    t, lat, _ = random_cases(1000, seed=6)
    east, west = spa_angles(t, lat, 180.0), spa_angles(t, lat, -180.0)
    assert direction_error_deg(*east, *west).max() < 1e-9
    for lon in (179.9999, -179.9999, 180.0, -180.0):
        assert _spa_vs_pvlib(pvlib_spa, t, lat, lon)[2].max() < SPA_MAX_DEG
    # Kiritimati (+14) and Niue (-11): one instant, wall clocks a calendar day apart
    assert utc_seconds("2024-01-01T12:00", "Pacific/Kiritimati") == \
        utc_seconds("2023-12-31T11:00", "Pacific/Niue")


def test_leap_days(pvlib_spa):
    for year in (2000, 2024, 2048):
        t = utc_seconds(f"{year}-02-29T00:00:00Z") + np.arange(-86400.0, 2 * 86400.0, 3600.0)
        assert _spa_vs_pvlib(pvlib_spa, t, *GLOCKNER)[2].max() < SPA_MAX_DEG
    one_second = np.diff(utc_seconds(["2024-02-29T23:59:59Z", "2024-03-01T00:00:00Z"]))
    assert one_second == 1.0
    with pytest.raises(UsageError):
        parse_time("2100-02-29T12:00:00Z")  # 2100 is no leap year
    assert utc_seconds("2000-03-01T00:00:00Z") - utc_seconds("2000-02-28T00:00:00Z") == 2 * 86400


# --- time zones and inputs -----------------------------------------------------------------

def test_naive_times_need_a_zone_and_aware_times_refuse_a_second_one():
    for when in ("2023-11-20T09:00:00", datetime(2023, 11, 20, 9), np.datetime64("2023-11-20T09:00")):
        with pytest.raises(UsageError, match="zone"):
            utc_seconds(when)
    with pytest.raises(UsageError, match="already has"):
        utc_seconds("2023-11-20T09:00:00+01:00", "Europe/Vienna")
    for bad in ("Mars/Olympus", "+25:00", 1.0):
        with pytest.raises(UsageError):
            utc_seconds("2023-11-20T09:00:00", bad)
    with pytest.raises(UsageError):
        utc_seconds("yesterday", "UTC")


def test_summer_time_gaps_and_repeats_are_errors_not_guesses():
    vienna = "Europe/Vienna"
    assert utc_seconds("2024-07-01T12:00", vienna) == utc_seconds("2024-07-01T10:00Z")
    assert utc_seconds("2024-01-01T12:00", vienna) == utc_seconds("2024-01-01T11:00Z")
    with pytest.raises(UsageError, match="does not exist"):
        utc_seconds("2024-03-31T02:30", vienna)
    with pytest.raises(UsageError, match="ambiguous"):
        utc_seconds("2024-10-27T02:30", vienna)
    assert utc_seconds("2024-10-27T02:30+01:00") - utc_seconds("2024-10-27T02:30+02:00") == 3600
    assert utc_seconds("2024-05-01T12:00", "+05:45") == utc_seconds("2024-05-01T06:15Z")


def test_datetime64_arrays_are_vectorised_per_zone():
    local = np.arange("2024-03-30T00", "2024-04-02T00", dtype="datetime64[h]")
    local = local[local != np.datetime64("2024-03-31T02")]  # skipped by the clock change
    got = utc_seconds(local, "Europe/Vienna")
    want = [datetime.fromisoformat(str(v)).replace(tzinfo=ZoneInfo("Europe/Vienna")).timestamp()
            for v in local]
    assert np.array_equal(got, want)
    assert np.array_equal(utc_seconds(local, "-03:00"), local.astype("datetime64[s]").astype(np.int64) + 10800.0)
    with pytest.raises(UsageError, match="NaT"):
        utc_seconds(np.array(["NaT"], "datetime64[s]"), "UTC")


def test_broadcasting_and_chunking():
    t, lat, lon = random_cases(40000, seed=7)  # more than one chunk
    az, zen = spa_angles(t, lat, lon)
    for part in (slice(0, 5), slice(16380, 16390), slice(39990, 40000)):
        a, z = spa_angles(t[part], lat[part], lon[part])
        assert np.array_equal(a, az[part]) and np.array_equal(z, zen[part])
    grid = sun_position(np.array(["2024-06-21T12:00", "2024-12-21T12:00", "2024-03-20T06:00"],
                                 "datetime64[s]")[:, None], np.array([-60.0, 0.0, 30.0, 89.0]), 10.0,
                        tz="UTC", algorithm="spa")
    assert grid.azimuth.shape == (3, 4) and grid.sun_light_dir().shape == (3, 4, 4)
    assert np.ndim(sun_position("2024-06-21T12:00Z", 0.0, 0.0).zenith) == 0


@pytest.mark.parametrize("kw", [dict(lat=91.0), dict(lon=-180.5), dict(lat=float("nan")),
                                dict(algorithm="nrel"), dict(pressure_hpa=0.0)])
def test_bad_arguments_are_usage_errors(kw):
    args = dict(lat=10.0, lon=10.0)
    args.update(kw)
    lat, lon = args.pop("lat"), args.pop("lon")
    with pytest.raises(UsageError):
        sun_position("2024-06-21T12:00Z", lat, lon, **args)


def test_delta_t_model_is_close_to_observed_values():
    observed = {2000: 63.8, 2010: 66.1, 2020: 69.4}  # IERS, seconds
    for year, value in observed.items():
        t = utc_seconds(f"{year}-07-01T00:00:00Z")
        assert abs(delta_t_seconds(t) - value) < 2.5
    assert T_2000 == utc_seconds("2000-01-01T00:00Z") and T_2051 == utc_seconds("2051-01-01T00:00Z")


# --- light direction ------------------------------------------------------------------------

def test_light_direction_formula_of_the_original():
    cases = {(90.0, 90.0): (-1, 0, 0), (0.0, 90.0): (0, -1, 0), (270.0, 90.0): (1, 0, 0),
             (180.0, 90.0): (0, 1, 0), (123.0, 0.0): (0, 0, -1)}
    for (az, zen), want in cases.items():
        assert np.allclose(light_direction(az, zen), want, atol=1e-12), (az, zen)
    az, zen = np.random.default_rng(8).uniform(0, 360, 100), np.random.default_rng(9).uniform(0, 180, 100)
    v = light_direction(az, zen)
    phi, theta = np.radians(360 - az - 270), np.radians(zen)
    raw = np.stack([-np.sin(theta) * np.cos(phi), -np.sin(theta) * np.sin(phi), -np.cos(theta)], -1)
    assert np.allclose(v, raw / np.linalg.norm(raw, axis=-1, keepdims=True), rtol=0, atol=1e-15)


def test_sun_light_dir_fills_shared_config():
    pos = sun_position("2023-11-20T09:00", *GLOCKNER, tz="Europe/Vienna")
    value = pos.sun_light_dir()
    assert value[3] == 0.0 and abs(np.linalg.norm(value) - 1) < 1e-12
    assert value[2] < 0 and value[0] < 0 < value[1]  # sun in the south-east, light goes north-west
    stored = SHARED_CONFIG.unpack(SHARED_CONFIG.pack({"sun_light_dir": value}))["sun_light_dir"]
    assert np.allclose(stored, value, atol=1e-7)


# --- command line ---------------------------------------------------------------------------

def test_cli_json_and_text(capsys):
    assert sun_main(["47.07386676653372", "12.694470292406267", "2023-11-20T09:00",
                         "--tz", "Europe/Vienna", "--algorithm", "suncalc", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["utc"] == "2023-11-20T08:00:00Z" and res["algorithm"] == "suncalc"
    assert abs(res["azimuth_deg"] - 138.0903) < 1e-3 and abs(res["zenith_deg"] - 77.3945) < 1e-3
    assert res["apparent_elevation_deg"] - res["elevation_deg"] == pytest.approx(res["refraction_deg"])
    assert np.allclose(res["light_dir"], light_direction(res["azimuth_deg"], res["zenith_deg"]))
    assert sun_main(["-33.9", "-70.6", "2024-06-21T12:00:00-04:00", "--algorithm", "spa"]) == 0
    out = capsys.readouterr().out
    assert "algorithm  spa" in out and "light_dir" in out and "apparent" in out


def test_cli_errors_exit_2(capsys):
    assert sun_main(["47", "12", "2023-11-20T09:00"]) == 2
    assert "no time zone" in capsys.readouterr().err
    assert sun_main(["95", "12", "2023-11-20T09:00Z"]) == 2


@pytest.mark.slow
def test_benchmark_runs(pvlib_spa):
    """Through the command line (tests import nothing from benchmarks/)."""
    proc = subprocess.run([sys.executable, str(ROOT / "cli.py"), "bench", "sun", "--instants", "3000",
                           "--repeats", "1", "--json"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)["rows"]
    assert rows["spa (ours, truncated)"]["max_error_deg"] < SPA_MAX_DEG
    assert rows["suncalc (original)"]["max_error_deg"] > 0.2


# --- the acceptance figures ------------------------------------------------------------

@pytest.mark.slow
def test_spa_within_0_01_deg_of_pvlib_on_100000_random_samples(pvlib_spa):
    """100,000 (instant, site) pairs 2000-2050, latitudes uniform on the sphere: measured max
    1.05e-5 deg (target 0.01 deg); ~1 s for pvlib's numpy mode at 1.5e5 instants/s."""
    t, lat, lon = random_cases(100_000, seed=11)
    err = _spa_vs_pvlib(pvlib_spa, t, lat, lon)[2]
    print(f"spa vs pvlib, 1e5 samples: max {err.max():.2e} deg")
    assert err.max() <= 0.01 and err.max() < SPA_MAX_DEG


def test_polar_day_and_night_at_89_9_deg(pvlib_spa):
    hours = np.arange(0, 24 * 3600, 900.0)
    for day, lat, sign in (("2024-06-21", 89.9, 1), ("2024-12-21", 89.9, -1),
                           ("2024-06-21", -89.9, -1), ("2024-12-21", -89.9, 1)):
        t = utc_seconds(day + "T00:00:00Z") + hours
        pos, ref, err = _spa_vs_pvlib(pvlib_spa, t, lat, -123.4)
        assert (np.sign(pos.elevation) == sign).all() and (np.sign(90 - ref["zenith"]) == sign).all()
        assert np.ptp(pos.elevation) < 0.25 and err.max() < SPA_MAX_DEG  # the sun circles level


def test_equator_at_noon_compares_directions(pvlib_spa):
    # March equinox 2024 (03:06 UTC): local noon at 0 N on the meridian the sun crosses then
    t = utc_seconds("2024-03-20T03:06:00Z") + np.linspace(-900.0, 900.0, 181)
    pos, ref, err = _spa_vs_pvlib(pvlib_spa, t, 0.0, 135.0)
    assert pos.zenith.min() < 0.5 and err.max() < SPA_MAX_DEG


def test_sunrise_and_sunset_match_pvlib_rise_set(pvlib_spa):
    """At pvlib's SPA sunrise/sunset instants the apparent elevation (geometric + refraction)
    is the rise/set altitude -0.8333 deg."""
    import pandas as pd
    from pvlib.solarposition import sun_rise_set_transit_spa

    days = pd.DatetimeIndex(["2024-02-29", "2024-06-21", "2024-12-21", "2035-09-23"], tz="UTC")
    for lat, lon in (GLOCKNER, (-33.9, 18.4), (52.5, 13.4), (0.0, -78.5)):
        rst = sun_rise_set_transit_spa(days, lat, lon, delta_t=delta_t_seconds(utc_seconds(
            "2024-06-21T00:00Z")))
        for key in ("sunrise", "sunset"):
            t = np.array([ts.timestamp() for ts in rst[key]])
            pos = sun_position(np.asarray(t * 1e6, "datetime64[us]"), lat, lon, tz="UTC", algorithm="spa")
            assert np.abs(pos.apparent_elevation + 0.8333).max() < 0.01, (lat, key)  # measured 0.0025


def test_spa_with_and_without_time_zone_against_pvlib_local_index(pvlib_spa):
    import pandas as pd
    from pvlib.solarposition import spa_python

    local = pd.date_range("2024-02-28T18:00", "2024-03-01T06:00", freq="37min", tz="Pacific/Auckland")
    df = spa_python(local, -36.85, 174.76, delta_t=69.0, how="numpy")
    naive = np.array([ts.tz_localize(None).to_datetime64() for ts in local], "datetime64[us]")
    for pos in (sun_position(naive, -36.85, 174.76, tz="Pacific/Auckland", algorithm="spa", delta_t=69.0),
                sun_position([ts.isoformat() for ts in local], -36.85, 174.76, algorithm="spa", delta_t=69.0)):
        err = direction_error_deg(pos.azimuth, pos.zenith, df["azimuth"].to_numpy(), df["zenith"].to_numpy())
        assert err.max() < SPA_MAX_DEG
