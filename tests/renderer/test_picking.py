"""Read-back distance codes and picking: the original's log encoding, its range, the wider codecs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.errors import DistanceRangeError
from shaderkit.renderer.scene.picking import (
    BEYOND_CODE,
    FLOAT32_BITS,
    ORIGINAL_LOG,
    ORIGINAL_MAX_DISTANCE,
    SKY_CODE,
    WIDE_LOG,
    LogDistanceCodec,
    pick,
)
from shaderkit.renderer.scene.presets import preset_camera
from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world


def test_original_formula():
    assert ORIGINAL_MAX_DISTANCE == pytest.approx(442413.39, abs=0.01)
    for d in (1.5, 10.0, 1234.5, 100000.0):
        # u = uint(log(d) / 13 * 4294967295), up to float32 rounding of the GPU's arithmetic
        expected = math.log(d) / 13 * 4294967295
        assert abs(int(ORIGINAL_LOG.encode(d)) - expected) <= expected * 2 ** -23 + 1


def test_round_trip_precision_over_the_valid_range():
    d = np.geomspace(1.001, 442000.0, 200_000)
    back = ORIGINAL_LOG.decode(ORIGINAL_LOG.encode(d))
    rel = np.abs(back - d) / d
    # float32 on the GPU (log, divide, multiply) leaves ~24 significant bits
    assert rel.max() <= 1e-6
    assert np.max(np.abs(back - d)[d < 1000]) < 1e-3  # under a millimetre within 1 km
    assert np.all(np.isfinite(back))


def test_range_limits_are_explicit():
    codes = ORIGINAL_LOG.encode(np.array([0.5, 1.0, np.nan, 442413.0, 442414.0, 1e6]))
    assert codes[0] == codes[1] == codes[2] == SKY_CODE  # below 1 (never drawn with near = 1) and NaN
    assert codes[3] not in (SKY_CODE, BEYOND_CODE)  # still representable
    assert codes[4] == codes[5] == BEYOND_CODE
    decoded = ORIGINAL_LOG.decode(codes)
    assert np.isnan(decoded[0]) and np.isinf(decoded[4])
    assert decoded[3] == pytest.approx(442413.0, rel=1e-6)
    with pytest.raises(DistanceRangeError, match="442413"):
        ORIGINAL_LOG.encode(500000.0, strict=True)
    with pytest.raises(DistanceRangeError):
        ORIGINAL_LOG.encode(0.5, strict=True)
    with pytest.raises(UsageError):
        LogDistanceCodec(10.0, 1.0)


def test_encodings_without_the_limit():
    far = np.array([1.0, 442413.0, 5e5, 1e6, 3.9e7])
    exact = FLOAT32_BITS.decode(FLOAT32_BITS.encode(far))
    np.testing.assert_array_equal(exact, far.astype(np.float32).astype(np.float64))
    assert np.max(np.abs(exact - far) / far) <= 2 ** -24
    assert np.isnan(FLOAT32_BITS.decode(np.uint32(0)))  # cleared buffer = sky
    wide = WIDE_LOG.decode(WIDE_LOG.encode(far[:4]))
    assert np.max(np.abs(wide - far[:4]) / far[:4]) < 2e-6


def test_pick_back_to_the_world_point_and_lat_lon_alt():
    cam = preset_camera("grossglockner")
    summit = lat_lon_alt_to_world(47.07386676653372, 12.694470292406267, 3798.0)
    rel = summit - cam.position
    clip = cam.view_projection() @ np.append(rel, 1.0)
    ndc = clip[:2] / clip[3]
    distance = float(np.linalg.norm(rel))
    for codec, tolerance in ((ORIGINAL_LOG, 1e-6), (FLOAT32_BITS, 1e-7), (WIDE_LOG, 2e-6)):
        result = pick(cam, ndc, int(codec.encode(distance)), codec)
        assert result.hit and result.distance == pytest.approx(distance, rel=tolerance)
        np.testing.assert_allclose(result.world, summit, atol=distance * tolerance + 1e-6)
        assert (result.lat, result.lon) == pytest.approx((47.07386676653372, 12.694470292406267), abs=1e-7)
        assert result.alt == pytest.approx(3798.0, abs=0.01)


def test_pick_sky_and_beyond_range():
    cam = preset_camera("wien")
    sky = pick(cam, (0.0, 0.9), SKY_CODE)
    assert sky.status == "sky" and not sky.hit and sky.world is None
    far = pick(cam, (0.0, 0.0), int(ORIGINAL_LOG.encode(600000.0)))
    assert far.status == "beyond_range" and far.distance == pytest.approx(ORIGINAL_MAX_DISTANCE)
    assert far.world is None
    # the same far point is an ordinary hit with the float32 codec
    assert pick(cam, (0.0, 0.0), int(FLOAT32_BITS.encode(600000.0)), FLOAT32_BITS).hit
    with pytest.raises(UsageError, match="uint32"):
        pick(cam, (0.0, 0.0), 2 ** 32)
