"""DEM readers and DEM-backed tiles: the Austria GeoTIFF, the embedded Jacksboro DEM, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image, TiffImagePlugin, TiffTags

from shaderkit.errors import ShaderkitError, SourceReadError
from shaderkit.renderer.errors import DemCrsError, DemFormatError, DemNotFoundError, NoDataTileError
from shaderkit.renderer.terrain.dem import dem_from_arrays, open_dem, read_geotiff, read_npz
from shaderkit.renderer.terrain.demtiles import DemTileSource, fill_nodata, native_zoom
from shaderkit.renderer.terrain.geo import TileId, tile_for_lonlat, tile_lonlat_bounds
from tests.conftest import unavailable

GLOCKNER = (12.694470292406267, 47.07386676653372)  # lon, lat; summit 3798 m


def write_geotiff(path, values, *, geokeys=(1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 1, 2048, 0, 1, 4326),
                  scale=(0.01, 0.01, 0.0), tiepoint=(0.0, 0.0, 0.0, 10.0, 48.0, 0.0), nodata="-9999"):
    ifd = TiffImagePlugin.ImageFileDirectory_v2()
    if scale is not None:
        ifd[33550] = scale
        ifd.tagtype[33550] = TiffTags.DOUBLE
    if tiepoint is not None:
        ifd[33922] = tiepoint
        ifd.tagtype[33922] = TiffTags.DOUBLE
    if geokeys is not None:
        ifd[34735] = geokeys
        ifd.tagtype[34735] = TiffTags.SHORT
    if nodata is not None:
        ifd[42113] = nodata
        ifd.tagtype[42113] = TiffTags.ASCII
    Image.fromarray(np.asarray(values, dtype=np.float32), "F").save(path, tiffinfo=ifd)
    return path


# ---- the Austria GeoTIFF ---------------------------------------------------------------------

def test_austria_geotiff_metadata(austria_dem):
    assert austria_dem.shape == (350, 620)
    assert austria_dem.crs == "EPSG:4326"
    b = austria_dem.bounds
    assert (b.xmin, b.xmax) == pytest.approx((9.075279, 17.589680), abs=1e-6)
    assert (b.ymin, b.ymax) == pytest.approx((46.077736, 49.298349), abs=1e-6)
    assert austria_dem.cell_lon == pytest.approx(0.013733, abs=1e-6)
    assert austria_dem.cell_lat == pytest.approx(0.009202, abs=1e-6)
    assert austria_dem.nodata_fraction == pytest.approx(0.05, abs=0.01)  # -999999 -> NaN
    assert np.nanmax(austria_dem.heights) == pytest.approx(3824.76, abs=0.01)
    assert np.nanmin(austria_dem.heights) > 0


@pytest.mark.parametrize("z, lowest", [(8, 250), (10, 500), (12, 1000)])
def test_grossglockner_tile_is_plausible(austria_source, z, lowest):
    tile = tile_for_lonlat(*GLOCKNER, z)
    data = austria_source.height_tile(tile)
    assert data.height_rgb.shape == (65, 65, 3) and data.height_rgb.dtype == np.uint8
    h = data.heights_m()
    assert data.valid is None  # all of it on real data
    # a 1 km DEM smooths the 3798 m summit; the area is high alpine, nothing below the valleys
    assert 2800 < h.max() < 3800
    assert h.min() > lowest
    lo, hi = austria_source.height_range(tile)
    assert lo <= h.min() and h.max() <= hi  # conservative range without generating the tile


def test_tiles_share_their_borders_exactly(austria_source):
    t = tile_for_lonlat(*GLOCKNER, 11)
    here = austria_source.height_tile(t).height_rgb
    east = austria_source.height_tile(TileId(t.z, t.x + 1, t.y)).height_rgb
    north = austria_source.height_tile(TileId(t.z, t.x, t.y + 1)).height_rgb
    np.testing.assert_array_equal(here[:, -1], east[:, 0])
    np.testing.assert_array_equal(here[0, :], north[-1, :])


def test_nodata_edge_tile_is_filled_and_masked(austria_source, austria_dem):
    # the raster's north-west corner is nodata (outside Austria); find a partly valid tile there
    partial = None
    for z in (9, 10):
        for dx in range(0, 6):
            tile = tile_for_lonlat(austria_dem.west + 0.3 + dx * 0.2, 47.6, z)
            try:
                data = austria_source.height_tile(tile)
            except NoDataTileError:
                continue
            if data.valid is not None and 0.05 < data.valid.mean() < 0.95:
                partial = data
                break
        if partial:
            break
    assert partial is not None
    h = partial.heights_m()
    assert np.all(np.isfinite(h)) and h.max() < 4000  # fill continues the terrain, no -999999 cliffs
    assert 0.0 < partial.valid_fraction < 1.0


def test_all_nodata_tiles(austria_source, austria_dem):
    far = tile_for_lonlat(0.0, 0.0, 6)  # off Africa: outside the DEM
    with pytest.raises(NoDataTileError) as info:
        austria_source.height_tile(far)
    assert isinstance(info.value, ShaderkitError) and isinstance(info.value, LookupError)
    assert austria_source.fetch(far).empty  # the tile-source interface: an empty tile
    assert austria_source.height_range(far) is None
    # inside the raster but on its nodata border (north-west corner)
    corner = tile_for_lonlat(austria_dem.west + 0.01, austria_dem.north - 0.01, 12)
    with pytest.raises(NoDataTileError):
        austria_source.height_tile(corner)


def test_generation_is_lazy_and_cached(austria_dem):
    source = DemTileSource(austria_dem, cache_size=4)
    assert source._pyramid is None  # nothing computed before the first tile
    tile = tile_for_lonlat(*GLOCKNER, 9)
    first = source.fetch(tile)
    assert source.fetch(tile) is first
    assert source.cache.hits == 1 and source.cache.misses == 1
    for dx in range(1, 6):
        source.fetch(TileId(tile.z, tile.x + dx, tile.y))
    assert len(source.cache) == 4  # LRU bound


def test_coarse_tiles_average_instead_of_alias(austria_source, austria_dem):
    # zoom 5 vertices are ~5 DEM cells apart: the box-filtered level is smoother than point samples
    tile = tile_for_lonlat(*GLOCKNER, 5)
    h = austria_source.height_tile(tile).heights_m()
    assert np.nanmax(austria_dem.heights) > h.max() > 1500


def test_native_zoom(austria_dem):
    # ~1 km cells at 47 N: zoom 9 vertices are ~834 m apart on the ground
    assert native_zoom(austria_dem) == 9
    assert DemTileSource(austria_dem).max_zoom == 11


# ---- the embedded default --------------------------------------------------------------------

def test_jacksboro_keys_really_are_swapped():
    from shaderkit.renderer.terrain.dem import jacksboro_path

    try:
        path = jacksboro_path()
    except SourceReadError as err:
        unavailable(str(err))
    with np.load(path) as raw:
        # verified, not assumed: 'ymin' is the north edge, and the spans are cell edges
        assert float(raw["ymin"]) > float(raw["ymax"])
        assert raw["elevation"].shape == (344, 403) and raw["elevation"].dtype == np.int16
        assert float(raw["ymin"]) - float(raw["ymax"]) == pytest.approx(344 * float(raw["dy"]), rel=1e-9)
        assert float(raw["xmax"]) - float(raw["xmin"]) == pytest.approx(403 * float(raw["dx"]), rel=1e-9)
        arrays = {k: raw[k] for k in raw.files}
    with pytest.raises(DemFormatError, match="swapped"):
        dem_from_arrays(arrays, name="jacksboro", crs="EPSG:4326")


def test_jacksboro_default(jacksboro):
    assert jacksboro.shape == (344, 403)
    assert jacksboro.south < jacksboro.north
    assert (jacksboro.south, jacksboro.north) == pytest.approx((36.44625, 36.7329167), abs=1e-6)
    assert (jacksboro.west, jacksboro.east) == pytest.approx((-84.41375, -84.0779167), abs=1e-6)
    assert jacksboro.cell_lon * 3600 == pytest.approx(3.0) and jacksboro.cell_lat * 3600 == pytest.approx(3.0)
    assert (np.nanmin(jacksboro.heights), np.nanmax(jacksboro.heights)) == (236.0, 1076.0)
    # Jellico, TN (36.5878 N, 84.1277 W, ~300 m) lies in a valley: row 0 must be north
    r = int((jacksboro.north - 36.5878) / jacksboro.cell_lat)
    c = int((-84.1277 - jacksboro.west) / jacksboro.cell_lon)
    assert jacksboro.heights[r - 3:r + 4, c - 3:c + 4].min() < 320
    source = DemTileSource(jacksboro)
    tile = tile_for_lonlat(-84.25, 36.59, 12)
    h = source.height_tile(tile).heights_m()
    assert 236 <= h.min() and h.max() <= 1076.125
    assert native_zoom(jacksboro) == 13


# ---- bad input -------------------------------------------------------------------------------

def test_missing_dem(tmp_path):
    for name in ("nope.tif", "nope.npz"):
        with pytest.raises(DemNotFoundError) as info:
            open_dem(tmp_path / name)
        assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, SourceReadError)


def test_geotiff_without_crs(tmp_path):
    path = write_geotiff(tmp_path / "nocrs.tif", np.ones((4, 4)), geokeys=None)
    with pytest.raises(DemCrsError, match="no CRS"):
        read_geotiff(path)
    path = write_geotiff(tmp_path / "noref.tif", np.ones((4, 4)), scale=None, tiepoint=None)
    with pytest.raises(DemCrsError, match="not geo-referenced"):
        read_geotiff(path)


def test_geotiff_with_unsupported_crs(tmp_path):
    mercator = (1, 1, 0, 2, 1024, 0, 1, 1, 3072, 0, 1, 3857)
    with pytest.raises(DemCrsError, match="EPSG:3857"):
        read_geotiff(write_geotiff(tmp_path / "merc.tif", np.ones((4, 4)), geokeys=mercator))


def test_geotiff_georeference_and_nodata(tmp_path):
    values = np.arange(12, dtype=np.float32).reshape(3, 4)
    values[0, 0] = -9999
    dem = read_geotiff(write_geotiff(tmp_path / "small.tif", values))
    assert dem.bounds == pytest.approx((10.0, 47.97, 10.04, 48.0))
    assert np.isnan(dem.heights[0, 0]) and dem.heights[2, 3] == 11
    # PixelIsPoint: the tiepoint is a cell centre, so the edges move out by half a cell
    point = (1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 2, 2048, 0, 1, 4326)
    dem = read_geotiff(write_geotiff(tmp_path / "point.tif", values, geokeys=point))
    assert dem.bounds == pytest.approx((9.995, 47.975, 10.035, 48.005))


def test_all_nodata_dem_and_non_tiff(tmp_path):
    with pytest.raises(DemFormatError, match="every cell is nodata"):
        read_geotiff(write_geotiff(tmp_path / "empty.tif", np.full((4, 4), -9999.0)))
    png = tmp_path / "fake.tif"
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(png, format="PNG")
    with pytest.raises(DemFormatError, match="not a TIFF"):
        read_geotiff(png)


def test_npz_needs_a_crs(tmp_path):
    path = tmp_path / "dem.npz"
    np.savez(path, elevation=np.ones((4, 5), np.int16), xmin=10.0, xmax=10.05, ymin=47.0, ymax=47.04,
             dx=0.01, dy=0.01)
    with pytest.raises(DemCrsError, match="no CRS"):
        read_npz(path)
    dem = read_npz(path, crs="EPSG:4326")
    assert dem.bounds == pytest.approx((10.0, 47.0, 10.05, 47.04))
    with pytest.raises(DemCrsError, match="not supported"):
        read_npz(path, crs="EPSG:31287")


def test_fill_nodata_is_smooth_and_keeps_valid_cells():
    rng = np.random.default_rng(5)
    h = rng.uniform(100, 200, (40, 50)).astype(np.float32)
    h[:, :10] = np.nan
    filled = fill_nodata(h)
    assert np.all(np.isfinite(filled))
    np.testing.assert_array_equal(filled[:, 10:], h[:, 10:])
    assert 100 <= filled.min() and filled.max() <= 200


def test_tile_lonlat_bounds_of_grossglockner_tile():
    b = tile_lonlat_bounds(tile_for_lonlat(*GLOCKNER, 9))
    assert b.xmin <= GLOCKNER[0] < b.xmax and b.ymin <= GLOCKNER[1] < b.ymax
