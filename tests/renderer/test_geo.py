"""Web Mercator and TMS tile maths against closed forms and the original's own numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.terrain import geo
from shaderkit.renderer.terrain.geo import TileId

O = 20037508.342789244


def test_origin_shift_is_pi_times_the_semi_major_axis():
    assert geo.ORIGIN_SHIFT == pytest.approx(O, abs=1e-9)
    x, y = geo.lonlat_to_mercator(180.0, 0.0)
    assert float(x) == pytest.approx(O, abs=1e-6) and float(y) == pytest.approx(0.0, abs=1e-9)
    # the Mercator square ends where y = O
    assert float(geo.lonlat_to_mercator(0.0, geo.MAX_LATITUDE)[1]) == pytest.approx(O, rel=1e-12)
    assert geo.MAX_LATITUDE == pytest.approx(85.0511287798, abs=1e-9)


def test_forward_matches_the_closed_form_and_published_values():
    lat, lon = 47.07386676653372, 12.694470292406267
    x, y = geo.lonlat_to_mercator(lon, lat)
    assert float(x) == pytest.approx((lon + 180) * O / 180 - O, abs=1e-9)
    expected_y = O * math.log(math.tan(math.pi / 4 + math.radians(lat) / 2)) / math.pi
    assert float(y) == pytest.approx(expected_y, abs=1e-9)
    # EPSG:3857 northings quoted for 45 N and 60 N; 90 E is half of O
    assert float(geo.lonlat_to_mercator(0.0, 45.0)[1]) == pytest.approx(5621521.486192066, abs=1e-6)
    assert float(geo.lonlat_to_mercator(0.0, 60.0)[1]) == pytest.approx(8399737.889818357, abs=1e-6)
    assert float(geo.lonlat_to_mercator(90.0, 0.0)[0]) == pytest.approx(O / 2, abs=1e-8)


def test_round_trip_to_1e_9_degrees():
    rng = np.random.default_rng(1)
    lon = rng.uniform(-180, 180, 100_000)
    lat = rng.uniform(-85.05, 85.05, 100_000)
    lon2, lat2 = geo.mercator_to_lonlat(*geo.lonlat_to_mercator(lon, lat))
    assert np.max(np.abs(lon2 - lon)) < 1e-9
    assert np.max(np.abs(lat2 - lat)) < 1e-9
    world = geo.lat_lon_alt_to_world(lat, lon, rng.uniform(0, 8000, lat.size))
    back = geo.world_to_lat_lon_alt(world)
    assert np.max(np.abs(back[:, 0] - lat)) < 1e-9 and np.max(np.abs(back[:, 1] - lon)) < 1e-9


def test_latitude_height_scale():
    # 100 world z units are 68 m at 47 N (REFERENCE section 1)
    assert 100.0 / float(geo.height_scale(47.0)) == pytest.approx(68.2, abs=0.05)
    assert float(geo.height_scale(0.0)) == 1.0
    assert float(geo.height_scale(60.0)) == pytest.approx(2.0, rel=1e-12)
    world = geo.lat_lon_alt_to_world(47.0, 11.0, 3000.0)
    assert world[2] == pytest.approx(3000.0 / math.cos(math.radians(47.0)), rel=1e-12)
    assert geo.world_to_lat_lon_alt(world)[2] == pytest.approx(3000.0, rel=1e-12)


def test_tile_bounds_closed_form():
    for z, x, y in [(0, 0, 0), (1, 1, 0), (7, 68, 82), (18, 140000, 170000)]:
        w = 2 * O / 2 ** z
        b = geo.tile_bounds(TileId(z, x, y))
        assert (b.xmin, b.ymin) == pytest.approx((-O + x * w, -O + y * w), abs=1e-6)
        assert b.width == pytest.approx(w, rel=1e-12)
    # README: TMS 6/34/41 spans lat 45.089..48.923, lon 11.25..16.875
    lb = geo.tile_lonlat_bounds(TileId(6, 34, 41))
    assert (lb.xmin, lb.xmax) == pytest.approx((11.25, 16.875), abs=1e-9)
    assert (lb.ymin, lb.ymax) == pytest.approx((45.089, 48.923), abs=1e-3)


def test_tms_xyz_and_quadtree():
    t = TileId(9, 274, 332)
    assert t.y_xyz == 2 ** 9 - 1 - 332 == 179
    assert TileId.from_xyz(9, 274, 179) == t
    assert TileId.parse("9/274/332") == t and str(t) == "9/274/332"
    children = t.children()
    assert all(c.parent() == t for c in children)
    sw = geo.tile_bounds(children[0])
    assert (sw.xmin, sw.ymin) == pytest.approx(geo.tile_bounds(t)[:2], abs=1e-6)
    # the tile containing a point contains it
    lon, lat = 12.694470292406267, 47.07386676653372
    for z in range(0, 19):
        tile = geo.tile_for_lonlat(lon, lat, z)
        lb = geo.tile_lonlat_bounds(tile)
        assert lb.xmin <= lon < lb.xmax and lb.ymin <= lat < lb.ymax


def test_vertex_grid_is_edge_to_edge_north_first():
    t = TileId(10, 548, 664)
    xs, ys = geo.tile_vertex_grid(t)
    b = geo.tile_bounds(t)
    assert xs.shape == (65, 65)
    assert (xs[0, 0], ys[0, 0]) == pytest.approx((b.xmin, b.ymax))
    assert (xs[-1, -1], ys[-1, -1]) == pytest.approx((b.xmax, b.ymin))
    # the east column of one tile is the west column of its eastern neighbour, exactly
    xs_e, _ = geo.tile_vertex_grid(TileId(10, 549, 664))
    np.testing.assert_array_equal(xs[:, -1], xs_e[:, 0])


@pytest.mark.parametrize("bad", [(-1, 0, 0), (31, 0, 0), (2, 4, 0), (2, 0, -1)])
def test_bad_tile_ids(bad):
    with pytest.raises(UsageError):
        TileId(*bad).validated()


def test_bad_tile_text():
    with pytest.raises(UsageError, match="z/x/y"):
        TileId.parse("9/274")
    with pytest.raises(UsageError, match="no parent"):
        TileId(0, 0, 0).parent()
