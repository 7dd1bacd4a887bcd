"""Albedo: ortho photo where there is one, hypsometric tint otherwise (never a flat colour)."""

from __future__ import annotations

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.terrain.albedo import HYPSOMETRIC_STOPS, NODATA_GREY, hypsometric_tint, tile_albedo
from shaderkit.renderer.terrain.geo import TileId
from shaderkit.renderer.terrain.heights import encode_heights
from shaderkit.renderer.terrain.tiledata import TileData


def test_tint_hits_its_stops_and_interpolates():
    alts = np.array([s[0] for s in HYPSOMETRIC_STOPS])
    np.testing.assert_array_equal(hypsometric_tint(alts), [s[1] for s in HYPSOMETRIC_STOPS])
    mid = hypsometric_tint(np.array([150.0]))[0]
    lo, hi = np.array(HYPSOMETRIC_STOPS[0][1]), np.array(HYPSOMETRIC_STOPS[1][1])
    np.testing.assert_allclose(mid, (lo + hi) / 2, atol=0.5)
    np.testing.assert_array_equal(hypsometric_tint(np.array([-50.0, 9000.0])),
                                  [HYPSOMETRIC_STOPS[0][1], HYPSOMETRIC_STOPS[-1][1]])


def test_ortho_wins_over_tint():
    photo = np.full((256, 256, 3), 7, np.uint8)
    data = TileData(TileId(1, 0, 0), encode_heights(np.zeros((65, 65))), photo)
    albedo = tile_albedo(data)
    assert albedo.kind == "ortho" and albedo.rgb is photo


def test_tint_follows_the_terrain(austria_source):
    from shaderkit.renderer.terrain.geo import tile_for_lonlat

    data = austria_source.fetch(tile_for_lonlat(12.6945, 47.0739, 10))
    albedo = tile_albedo(data)
    assert albedo.kind == "hypsometric" and albedo.rgb.shape == (256, 256, 3)
    assert albedo.rgb.reshape(-1, 3).std(axis=0).min() > 5  # varies with height: not a flat colour
    # the brightest pixels sit where the terrain is highest (snow white at the top of the ramp)
    h = data.heights_m()
    peak = np.unravel_index(np.argmax(h), h.shape)
    pr, pc = (int(round(v * 255 / 64)) for v in peak)
    assert albedo.rgb[pr, pc].mean() > np.median(albedo.rgb.mean(axis=2))


def test_nodata_is_marked():
    heights = np.full((65, 65), 3200.0)
    valid = np.ones((65, 65), bool)
    valid[:, :32] = False
    albedo = tile_albedo(TileData(TileId(5, 1, 1), encode_heights(heights), None, valid)).rgb
    snow = np.array(HYPSOMETRIC_STOPS[-1][1], float)
    np.testing.assert_allclose(albedo[128, 250], snow, atol=1)
    np.testing.assert_allclose(albedo[128, 5], snow * 0.4 + NODATA_GREY * 0.6, atol=1)


def test_empty_tile_and_bad_size():
    with pytest.raises(UsageError, match="empty"):
        tile_albedo(TileData(TileId(0, 0, 0)))
    with pytest.raises(UsageError, match="size"):
        tile_albedo(TileData(TileId(0, 0, 0), encode_heights(np.zeros((65, 65)))), size=0)
