"""The no-data mask through PNG height tiles (issue 15, item 3: the pyramid and the server).

The original's height PNG uses R and G (raw = R * 256 + G) and writes B = 0; its readers ignore
B (REFERENCE.md section 1; the tiles in ../shared/data/alpine_tiles have B = 0 everywhere).  Our
writers put B = 255 on a sample whose height was extrapolated over no data (TileData.valid
False): the pyramid builder (``cli.py tiles``), ``write_tile_folder`` and the server's DEM tiles.
FolderTileSource / HttpTileSource read it back (valid = B == 0, None when all valid, height_rgb
with B = 0 again), so ``render --tiles DIR`` cuts the surface at the DEM's edge as ``render``
over the DEM itself does (test_data_edge), and an all-valid tile stays R16UI.
"""

from __future__ import annotations

import numpy as np
import pytest

from .pipeline_support import embedded_source, gl_ok, shared_cache  # noqa: F401
from .test_data_edge import EDGE_SLACK_M, outside_dem, render_default


def test_flag_round_trip_and_the_original_bytes():
    from shaderkit.renderer.terrain.heights import (
        NODATA_B,
        decode_heights,
        encode_heights,
        split_nodata_flag,
        valid_from_rgb,
        with_nodata_flag,
    )

    rng = np.random.default_rng(3)
    rgb = encode_heights(rng.uniform(0, 4000, (65, 65)))
    valid = rng.random((65, 65)) > 0.3
    flagged = with_nodata_flag(rgb, valid)
    assert set(np.unique(flagged[..., 2])) == {0, NODATA_B}
    np.testing.assert_array_equal(flagged[..., 2] == 0, valid)
    np.testing.assert_array_equal(decode_heights(flagged), decode_heights(rgb))  # B is ignored
    np.testing.assert_array_equal(valid_from_rgb(flagged), valid)
    back, mask = split_nodata_flag(flagged)
    np.testing.assert_array_equal(back, rgb)
    np.testing.assert_array_equal(mask, valid)
    # all valid: the original's bytes (B = 0), read back as None
    np.testing.assert_array_equal(with_nodata_flag(rgb, None), rgb)
    assert valid_from_rgb(with_nodata_flag(rgb, np.ones((65, 65), bool))) is None
    assert split_nodata_flag(rgb)[1] is None


@pytest.fixture(scope="module")
def embedded_pyramid(jacksboro, tmp_path_factory):
    """A pyramid (cli.py tiles) of the embedded DEM, saved as an NPZ with its CRS first."""
    from shaderkit.renderer.terrain.pyramid import build_pyramid

    root = tmp_path_factory.mktemp("embedded_pyramid")
    dem = root / "jacksboro.npz"
    np.savez(dem, elevation=jacksboro.heights, xmin=jacksboro.west, xmax=jacksboro.east,
             ymin=jacksboro.south, ymax=jacksboro.north, crs="EPSG:4326")
    out = root / "tiles"
    summary = build_pyramid(dem, out, jobs=1, progress=False)
    assert summary.written > 100
    return out


def _edge_tiles(source, root):
    from shaderkit.renderer.terrain.geo import TileId
    from shaderkit.renderer.terrain.pyramid import iter_tile_files

    tiles = [TileId(int(p.parent.parent.name), int(p.parent.name), int(p.stem)) for p in iter_tile_files(root)]
    return tiles, [t for t in tiles if source.fetch(t).valid is not None]


def test_pyramid_round_trip_keeps_the_mask(embedded_pyramid, embedded_source):  # noqa: F811
    from shaderkit.renderer.terrain.heights import NODATA_B, read_height_png
    from shaderkit.renderer.terrain.tilesource import FolderTileSource

    folder = FolderTileSource(embedded_pyramid)
    tiles, edge = _edge_tiles(embedded_source, embedded_pyramid)
    assert len(edge) > 20 and len(edge) < len(tiles), (len(edge), len(tiles))
    for t in tiles:
        want, got = embedded_source.fetch(t), folder.fetch(t)
        np.testing.assert_array_equal(got.height_rgb, want.height_rgb)   # B = 0 again
        if want.valid is None:
            assert got.valid is None, t                                   # stays R16UI
        else:
            np.testing.assert_array_equal(got.valid, want.valid)
    t = edge[len(edge) // 2]
    rgb = read_height_png((embedded_pyramid / f"{t.z}/{t.x}/{t.y}.png").read_bytes())
    np.testing.assert_array_equal(rgb[..., 2] == NODATA_B, ~embedded_source.fetch(t).valid)
    assert set(np.unique(rgb[..., 2])) == {0, NODATA_B}


def test_render_tiles_draws_no_terrain_beyond_the_dem(gl_ok, gl_context, shared_cache, embedded_pyramid,  # noqa: F811
                                                      embedded_source):  # noqa: F811
    """``render --tiles DIR`` (open_source -> FolderTileSource) on the embedded DEM's pyramid,
    test_data_edge's metric: no terrain pixel beyond the DEM by more than EDGE_SLACK_M; the same
    folder with its masks dropped (the tiles before the flag) finds the old streaks."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.tilesource import FolderTileSource, open_source

    from .pipeline_support import MasksDropped

    folder = open_source(str(embedded_pyramid))
    assert isinstance(folder, FolderTileSource)
    found = {}
    for name, source in (("flag", folder), ("dropped", MasksDropped(folder))):
        pipeline = Pipeline(gl_context, source, cache=shared_cache)
        try:
            frame, position = render_default(pipeline)
        finally:
            pipeline.release()
        found[name] = dict(outside_dem(frame, position, embedded_source.dem),
                           terrain=float((position[..., 3] > 0).mean()))
        if name == "flag":
            assert [t for t in frame.tiles if folder.fetch(t).valid is not None]
    print(f"render --tiles, terrain beyond the DEM: {found}")
    assert found["flag"]["pixels"] == 0 and found["flag"]["max_m"] <= EDGE_SLACK_M, found
    assert found["flag"]["terrain"] > 0.5, found
    assert found["dropped"]["pixels"] > 200 and found["dropped"]["max_m"] > 1000.0, found


def test_write_tile_folder_keeps_the_mask(embedded_source, tmp_path):  # noqa: F811
    from shaderkit.renderer.terrain.geo import tile_for_lonlat
    from shaderkit.renderer.terrain.tilesource import FolderTileSource, write_tile_folder

    dem = embedded_source.dem
    corner = tile_for_lonlat(dem.east, dem.north, 12)      # reaches past the north-east corner
    written = write_tile_folder(embedded_source, [corner], tmp_path)
    assert written == [corner]
    want, got = embedded_source.fetch(corner), FolderTileSource(tmp_path).fetch(corner)
    assert want.valid is not None
    np.testing.assert_array_equal(got.valid, want.valid)
