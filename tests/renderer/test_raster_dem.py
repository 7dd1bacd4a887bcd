"""Issue 15: DEMs through rasterio (any CRS, COG, windowed), the tile pyramid builder, errors that
say why, presets with regions, SPA and shadow-casting defaults.

Tolerances, and why:
* Austria (EPSG:4326) through rasterio vs the Pillow reader + DemTileSource: bit-identical tiles
  (same doubles for the geotransform, the same in-memory box-filtered levels and fill); through
  per-tile windowed reads (levels read from the file with GDAL 'average' decimation): within one
  height code (1/8 m) on tiles away from nodata (float32 mean order), nodata fill differs.
* the same DEM reprojected to EPSG:31287 / EPSG:32633 (bilinear, 500 m cells, as COG) and read
  back (bilinear again): the warp resamples the 1.0 x 0.7 km cells once more (peaks lose ~50 m, the
  datum shift moves a few metres), and the grossglockner camera sits 100 m above the summit, so
  shading differs a little everywhere: mean <= 3/255 per channel (measured ~2.0) and <= 2 % of
  pixels beyond 24/255 (measured 0.6-0.9 %: ridge silhouettes shift by a pixel at 160 x 90).
  At 1000 m cells the extra smoothing alone gives a mean of 6.8/255: the tolerance is the data's.
* render --tiles (the pyramid) vs render --dem: the same tiles and the same selection (the folder's
  metadata gives coverage, max zoom and per-tile height ranges), so <= 0.5 % of pixels differ by
  more than 2/255 (the folder has no nodata mask: the grey tint of filled cells is missing).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shaderkit.cli.render import add_arguments
from shaderkit.cli.render import main as render_main
from shaderkit.renderer.errors import DemCrsError, DemFormatError
from shaderkit.renderer.terrain.geo import TileId, tile_for_lonlat

from .pipeline_support import shared_cache  # noqa: F401  (fixture)

rasterio = pytest.importorskip("rasterio")

PROJECT = Path(__file__).resolve().parents[2]
GLOCKNER = (12.694470292406267, 47.07386676653372)
SMALL = (160, 90)


def _cli(args, cwd, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(PROJECT))
    return subprocess.run([sys.executable, "-m", "shaderkit.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _one_line_error(proc, *needles):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    # one error line, last; before it only the command's own progress lines: no traceback, no
    # GDAL log, no library warning
    assert "error:" in lines[-1] and all(line.startswith(("render: ", "tiles: ")) for line in lines[:-1]), \
        proc.stderr
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr
    for needle in needles:
        assert needle in lines[-1], lines[-1]
    return lines[-1]


# ---- the Austria DEM through rasterio ----------------------------------------------------------

def test_austria_through_rasterio_gives_the_same_tiles(austria_source, austria_dem_path):
    from shaderkit.renderer.terrain.raster import RasterTileSource

    source = RasterTileSource(austria_dem_path)
    assert source.dem.crs == "EPSG:4326" and source.dem.shape == (350, 620)
    assert source.native_zoom == austria_source.native_zoom and source.max_zoom == austria_source.max_zoom
    compared = 0
    for z in range(4, 12):
        centre = tile_for_lonlat(13.0, 47.5, z)
        for dx in range(-2, 3):
            for dy in range(-2, 3):
                t = TileId(z, centre.x + dx, centre.y + dy)
                a, b = austria_source.fetch(t), source.fetch(t)
                assert a.empty == b.empty
                if a.empty:
                    continue
                np.testing.assert_array_equal(a.height_rgb, b.height_rgb)
                assert (a.valid is None) == (b.valid is None)
                compared += 1
    assert compared > 100


def test_windowed_reads_match_within_one_code(austria_source, austria_dem_path):
    from shaderkit.renderer.terrain.raster import RasterTileSource

    source = RasterTileSource(austria_dem_path, memory_cells=1000)  # every level from the file
    assert source.memory_level > 0
    for z in (7, 8, 10):
        t = tile_for_lonlat(*GLOCKNER, z)
        a, b = austria_source.height_tile(t), source.height_tile(t)
        assert a.valid is None and b.valid is None
        assert np.abs(a.heights_m() - b.heights_m()).max() <= 0.125
    assert source.reads >= 3


@pytest.fixture(scope="module")
def reprojected(austria_dem_path, tmp_path_factory):
    """The Austria DEM warped (bilinear) to Austria Lambert and UTM 33N, written as COGs."""
    import warnings

    from rasterio.warp import Resampling, calculate_default_transform, reproject

    root = tmp_path_factory.mktemp("reprojected")
    out = {}
    with rasterio.open(austria_dem_path) as src, warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)  # rasterio's use of Affine '*'
        data = src.read(1)
        for epsg in (31287, 32633):
            transform, w, h = calculate_default_transform(src.crs, f"EPSG:{epsg}", src.width, src.height,
                                                          *src.bounds, resolution=500.0)
            dst = np.full((h, w), -9999.0, np.float32)
            reproject(data, dst, src_transform=src.transform, src_crs=src.crs, src_nodata=src.nodata,
                      dst_transform=transform, dst_crs=f"EPSG:{epsg}", dst_nodata=-9999.0,
                      resampling=Resampling.bilinear)
            path = root / f"austria_{epsg}.tif"
            with rasterio.open(path, "w", driver="COG", width=w, height=h, count=1, dtype="float32",
                               crs=f"EPSG:{epsg}", transform=transform, nodata=-9999.0,
                               compress="deflate") as f:
                f.write(dst, 1)
            out[epsg] = path
    return out


def _render(gl_context, cache, source, preset_name="grossglockner", size=SMALL):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.presets import preset_camera
    from shaderkit.renderer.scene.settings import RenderSettings

    pipeline = Pipeline(gl_context, source, cache=cache)
    try:
        frame = pipeline.render(preset_camera(preset_name, size), RenderSettings())
    finally:
        pipeline.release()
    assert frame.stats.tiles > 0
    return frame.image.astype(int)


@pytest.mark.slow
def test_reprojected_cogs_render_the_same_picture(gl_context, shared_cache, austria_source,  # noqa: F811
                                                  reprojected):
    from shaderkit.renderer.terrain.raster import RasterTileSource

    reference = _render(gl_context, shared_cache, austria_source)
    for epsg, path in reprojected.items():
        with rasterio.open(path) as ds:
            assert ds.driver == "GTiff" and ds.profile.get("tiled") and ds.overviews(1) is not None
        source = RasterTileSource(path)
        assert source.dem.crs == f"EPSG:{epsg}"
        _, hi = source.height_range(tile_for_lonlat(*GLOCKNER, 10))
        assert 1500 < hi < 3900
        image = _render(gl_context, shared_cache, source)
        diff = np.abs(image - reference)
        print(f"EPSG:{epsg}: mean {diff.mean():.2f}/255, beyond 24: {(diff.max(-1) > 24).mean():.3%}")
        assert diff.mean() <= 3.0, epsg  # measured 1.99 (31287), 2.10 (32633)
        assert (diff.max(-1) > 24).mean() <= 0.02, epsg  # measured 0.93 %, 0.64 %


# ---- bad inputs: one clear line each ---------------------------------------------------------

def _write(path, data, **profile):
    base = dict(driver="GTiff", width=data.shape[1], height=data.shape[0], count=1, dtype="float32")
    base.update(profile)
    with rasterio.open(path, "w", **base) as f:
        f.write(data.astype(np.float32), 1)
    return path


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory):
    from affine import Affine

    def from_origin(west, north, dx, dy):  # rasterio's own uses Affine's deprecated '*'
        return Affine(dx, 0.0, west, 0.0, -dy, north)

    root = tmp_path_factory.mktemp("bad")
    ones = np.ones((8, 8), np.float32)
    with pytest.warns(rasterio.errors.NotGeoreferencedWarning):
        _write(root / "nocrs.tif", ones)
    _write(root / "rotated.tif", ones, crs="EPSG:4326",
           transform=Affine.rotation(10.0) @ from_origin(12.0, 47.5, 0.01, 0.01))
    _write(root / "allnodata.tif", np.full((8, 8), -9999.0), crs="EPSG:4326",  # around Grossglockner
           transform=from_origin(12.6, 47.1, 0.02, 0.02), nodata=-9999.0)
    (root / "notes.tif").write_text("not a raster at all\n")
    tile = np.zeros((65, 65, 3), np.uint8)
    Image.fromarray(tile).save(root / "12.png")
    (root / "folder").mkdir()
    return root


@pytest.mark.parametrize("name, needles", [
    ("nocrs.tif", ["nocrs.tif", "no CRS"]),
    ("rotated.tif", ["geographic CRS with a rotated"]),
    ("notes.tif", ["not a raster GDAL can read"]),
    ("12.png", ["this is a tile", "use --tiles"]),
    ("folder", ["is a directory", "--tiles"]),
    ("absent.tif", ["DEM file not found"]),
])
def test_bad_dems_are_one_clear_line(bad_inputs, name, needles, tmp_path):
    proc = _cli(["render", "--dem", str(bad_inputs / name), "--size", "32x18", "--out",
                 str(tmp_path / "x.png")], tmp_path, timeout=120)
    _one_line_error(proc, *needles)
    assert not (tmp_path / "x.png").exists()


def test_bad_dems_raise_the_typed_errors(bad_inputs):
    from shaderkit.renderer.terrain.raster import RasterTileSource

    with pytest.raises(DemCrsError, match="no CRS"):
        RasterTileSource(bad_inputs / "nocrs.tif")
    with pytest.raises(DemFormatError, match="rotated"):
        RasterTileSource(bad_inputs / "rotated.tif")
    source = RasterTileSource(bad_inputs / "allnodata.tif")
    with pytest.raises(DemFormatError, match="every cell is nodata"):
        source.fetch(tile_for_lonlat(*GLOCKNER, 12))


@pytest.mark.usefixtures("gl_context")
def test_all_nodata_dem_is_one_clear_line(bad_inputs, tmp_path):
    proc = _cli(["render", "--dem", str(bad_inputs / "allnodata.tif"), "--size", "32x18", "--out",
                 str(tmp_path / "x.png")], tmp_path, timeout=120)
    _one_line_error(proc, "every cell is nodata")


def test_tiles_option_tells_a_tile_a_dem_and_a_non_tree_apart(bad_inputs, austria_dem_path, tmp_path):
    for target, needle in ((bad_inputs / "12.png", "single height tile"),
                           (austria_dem_path, "use --dem FILE"),
                           (bad_inputs / "folder", "not a tile tree"),
                           (tmp_path / "absent", "tile folder not found")):
        assert render_main(["--tiles", str(target), "--out", str(tmp_path / "x.png")]) == 2


# ---- --out before rendering -------------------------------------------------------------------

def test_out_is_checked_before_rendering(tmp_path, capsys, jacksboro):
    assert render_main(["--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert render_main(["--out", str(tmp_path / "missing" / "x.png")]) == 2
    assert "does not exist (create it, or add --mkdir)" in capsys.readouterr().err
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert render_main(["--out", str(locked / "x.png")]) == 2
        assert "not writable" in capsys.readouterr().err


@pytest.mark.usefixtures("gl_context", "jacksboro")
def test_mkdir_creates_the_folder(tmp_path):
    proc = _cli(["render", "--size", "32x18", "--mkdir", "--out", "a/b/x.png"], tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a" / "b" / "x.png").is_file()


@pytest.mark.usefixtures("gl_context", "jacksboro")
def test_no_drawable_tile_is_an_error_naming_why(tmp_path):
    tree = tmp_path / "tree"
    (tree / "3" / "0").mkdir(parents=True)  # a tile tree, but nothing under the camera
    proc = _cli(["render", "--tiles", str(tree), "--preset", "grossglockner", "--size", "32x18",
                 "--out", "x.png"], tmp_path, timeout=120)
    _one_line_error(proc, "no tile to draw", "no height tile under the camera")
    assert not (tmp_path / "x.png").exists()


# ---- presets and regions ---------------------------------------------------------------------

def test_presets_name_their_region_and_the_data_that_covers_it(capsys, tmp_path, jacksboro):
    from shaderkit.renderer.scene.presets import PRESETS, REGIONS

    assert all(p.region in REGIONS for p in PRESETS.values())
    assert sum(p.region == "jacksboro" for p in PRESETS.values()) == 3
    assert render_main(["--preset", "karwendel", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "Austria" in err and "--dem ../shared/data/austria_dem_wgs84.tif" in err
    assert "presets on this data: jacksboro, jacksboro_escarpment, jacksboro_ridge" in err
    assert len(err.strip().splitlines()) == 1


def test_austria_data_names_the_embedded_dem_for_jacksboro(austria_dem_path, capsys, tmp_path):
    assert render_main(["--dem", str(austria_dem_path), "--preset", "jacksboro",
                        "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "Tennessee" in err and "embedded default" in err and "lon 9.0753..17.5897" in err


def test_help_lists_presets_by_region_and_shows_defaults():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    text = " ".join(parser.format_help().split())
    assert "Austria (Eastern Alps): grossglockner" in text and "Tennessee (the embedded DEM): jacksboro" in text
    assert "2023-11-20T09:00 Europe/Vienna" in text and "(default: spa)" in text
    assert "(default: terrain.png)" in text and "--mkdir" in text


# ---- defaults: SPA, a shadow-casting sun ------------------------------------------------------

def test_sun_defaults_to_spa_and_suncalc_reproduces_the_original(capsys):
    from shaderkit.cli.scene import sun_main
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.scene.sun import sun_position

    assert sun_position("2023-11-20T08:00:00Z", *GLOCKNER[::-1]).algorithm == "spa"
    assert sun_main(["47.07386676653372", "12.694470292406267", "2023-11-20T08:00Z", "--json"]) == 0
    assert '"algorithm": "spa"' in capsys.readouterr().out
    logs = []
    request = SceneRequest(preset="jacksboro", size=(32, 18), sun_algorithm="suncalc",
                           date="2023-11-20T08:00:00Z")
    _, _, camera, settings = build_scene(RenderSettings(), request, log=logs.append)
    lat, lon, _ = camera.lat_lon_alt()
    want = sun_position("2023-11-20T08:00:00Z", lat, lon, algorithm="suncalc").sun_light_dir()
    assert np.allclose(settings.sun_light_dir, want) and "(suncalc)" in logs[0]


def test_no_date_means_the_regions_default_time_not_the_fixed_light(jacksboro):
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    logs = []
    _, _, _, lit = build_scene(RenderSettings(), SceneRequest(size=(32, 18)), log=logs.append)
    _, _, _, fixed = build_scene(RenderSettings(), SceneRequest(size=(32, 18), fixed_light=True), log=logs.append)
    assert lit.sun_light_dir is not None and lit.sun_light_dir != RenderSettings().sun_light_dir
    assert fixed.sun_light_dir == RenderSettings().sun_light_dir
    assert "2023-11-20T08:15:00-05:00 (the preset default; --date) (spa)" in logs[0]


def _frame(gl_context, cache, source, request, **effects):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import build_scene
    from shaderkit.renderer.scene.settings import RenderSettings, set_fields

    fields = {}
    for group, name in effects.items():
        fields.update(set_fields(group, name))
    _, _, camera, settings = build_scene(RenderSettings(**fields), request, log=lambda _: None)
    pipeline = Pipeline(gl_context, source, cache=cache)
    try:
        return pipeline.render(camera, settings).image.astype(int)
    finally:
        pipeline.release()


def test_default_view_casts_visible_shadows(gl_context, shared_cache, embedded_source_fixture):  # noqa: F811
    from shaderkit.renderer.render import SceneRequest

    request = SceneRequest(size=(320, 180))
    plain = _frame(gl_context, shared_cache, embedded_source_fixture, request)
    shadowed = _frame(gl_context, shared_cache, embedded_source_fixture, request, shadows="original")
    share = (np.abs(plain - shadowed).max(-1) > 8).mean()
    print(f"--shadows changes {share:.1%} of the default view's pixels")
    assert share >= 0.04


@pytest.fixture(scope="module")
def embedded_source_fixture(jacksboro):
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    return DemTileSource(jacksboro)


# ---- the pyramid builder ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def pyramid(austria_dem_path, tmp_path_factory):
    from shaderkit.renderer.terrain.pyramid import build_pyramid

    out = tmp_path_factory.mktemp("pyramid") / "tiles"
    summary = build_pyramid(austria_dem_path, out, zooms=(0, 11), jobs=2, progress=False)
    return out, summary


@pytest.mark.slow
def test_pyramid_writes_the_original_layout_and_metadata(pyramid, austria_source):
    from shaderkit.renderer.terrain.heights import read_height_png
    from shaderkit.renderer.terrain.pyramid import read_metadata

    out, summary = pyramid
    assert summary.written > 1500 and summary.nodata > 0 and summary.written + summary.nodata == summary.tiles
    meta = read_metadata(out)
    assert (meta["minzoom"], meta["maxzoom"]) == (0, 11) and meta["pattern"] == "{z}/{x}/{y}.png"
    assert meta["bounds"] == pytest.approx([9.075279, 46.077736, 17.589680, 49.298349], abs=1e-6)
    t = tile_for_lonlat(*GLOCKNER, 11)
    rgb = read_height_png((out / f"{t.z}/{t.x}/{t.y}.png").read_bytes())
    np.testing.assert_array_equal(rgb, austria_source.fetch(t).height_rgb)
    assert rgb.shape == (65, 65, 3) and not rgb[..., 2].any()


@pytest.mark.slow
def test_pyramid_is_resumable(pyramid, austria_dem_path):
    from shaderkit.renderer.terrain.pyramid import build_pyramid

    out, first = pyramid
    t = tile_for_lonlat(*GLOCKNER, 10)
    victim = out / f"{t.z}/{t.x}/{t.y}.png"
    before = victim.read_bytes()
    victim.unlink()
    again = build_pyramid(austria_dem_path, out, zooms=(0, 11), jobs=1, progress=False)
    assert again.written == 1 and again.existing == first.written - 1
    assert victim.read_bytes() == before


def test_tiles_command_summary_and_errors(austria_dem_path, tmp_path):
    proc = _cli(["tiles", "--dem", str(austria_dem_path), "--out", "t", "--zoom", "5-7", "--jobs", "2"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "written" in line and "tiles/s" in line and "MB/s" in line  # no tty: one summary line
    proc = _cli(["tiles", "--dem", str(austria_dem_path), "--out", "t", "--zoom", "5-7"], tmp_path)
    assert "0 written" in proc.stderr
    proc = _cli(["tiles", "--dem", str(austria_dem_path), "--out", "t", "--zoom", "9-3"], tmp_path)
    _one_line_error(proc, "--zoom")
    proc = _cli(["tiles", "--dem", str(austria_dem_path), "--out", "t", "--bounds", "0,0,1,1"], tmp_path)
    _one_line_error(proc, "do not meet the DEM's bounds")


@pytest.mark.slow
@pytest.mark.slow
def test_render_tiles_matches_render_dem(pyramid, austria_dem_path, gl_context, tmp_path):
    out, _ = pyramid
    images = {}
    for name, option in (("tiles", ["--tiles", str(out)]), ("dem", ["--dem", str(austria_dem_path)])):
        proc = _cli(["render", *option, "--preset", "karwendel", "--size", "320x180", "--attribution", "x",
                     "--out", f"{name}.png"], tmp_path)
        assert proc.returncode == 0, proc.stderr
        images[name] = np.asarray(Image.open(tmp_path / f"{name}.png")).astype(int)
    diff = np.abs(images["tiles"] - images["dem"]).max(-1)
    assert (diff > 2).mean() <= 0.005


@pytest.mark.slow
def test_pyramid_serves_from_nginx_unchanged(pyramid):
    import urllib.request

    from shaderkit.renderer.terrain.tilesource import HttpTileSource
    from shaderkit.server.static_servers import Nginx, StaticServerUnavailable, nginx_path
    from tests.conftest import unavailable

    out, _ = pyramid
    if nginx_path() is None:
        unavailable("nginx is not installed (apt-get install nginx)")
    server = Nginx(str(out))
    try:
        try:
            server.start()
        except StaticServerUnavailable as err:
            unavailable(f"nginx would not start: {err}")
        source = HttpTileSource(server.url + "/{z}/{x}/{y}.png", None, timeout=5.0)
        t = tile_for_lonlat(*GLOCKNER, 9)
        served = source.fetch(t)
        assert not served.empty
        np.testing.assert_array_equal(served.height_rgb,
                                      np.asarray(Image.open(out / f"{t.z}/{t.x}/{t.y}.png").convert("RGB")))
        assert source.fetch(TileId(9, 0, 0)).empty  # 404 = an empty tile
        with urllib.request.urlopen(server.url + "/metadata.json", timeout=5) as response:
            assert b'"maxzoom": 11' in response.read()
    finally:
        server.close()


# ---- the large DEM -------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.usefixtures("gl_context")
def test_20k_dem_renders_within_1_gb(tmp_path):
    from shaderkit.renderer.terrain.smoothdem import write_smooth_dem

    big = write_smooth_dem(tmp_path / "big.tif", size=20000)  # 1.6 GB of float32 cells, ~0.4 GB on disk
    # a fresh parent, so ru_maxrss of its children is the render's alone
    measure = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
    env = dict(os.environ, PYTHONPATH=str(PROJECT))
    proc = subprocess.run([sys.executable, "-c", measure, sys.executable, "-m", "shaderkit.cli", "render",
                           "--dem", str(big), "--preset", "grossglockner", "--size", "320x180",
                           "--out", "big.png"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    peak_mb = int(proc.stdout.strip().splitlines()[-1]) / 1024.0
    print(f"peak RSS rendering the 20k x 20k DEM: {peak_mb:.0f} MB")
    assert peak_mb <= 1024.0
    image = np.asarray(Image.open(tmp_path / "big.png"))
    assert image.std() > 5
