"""Golden images for the renderer tests: one tolerance table, diffs to tests/output/ on failure.

``SHADERKIT_REGEN_GOLDENS=1 pytest tests/renderer`` rewrites the goldens from this machine's
renders (then check the PNGs by eye before committing them).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

PROJECT = Path(__file__).resolve().parents[2]
GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
OUTPUT_DIR = Path(__file__).resolve().parents[1] / "output"
REGENERATE = os.environ.get("SHADERKIT_REGEN_GOLDENS") == "1"

# golden name -> (per-channel tolerance in 1/255 steps, allowed fraction of pixels beyond it).
# llvmpipe is deterministic run to run; the slack covers other Mesa/LLVM versions (rounding
# in the atmosphere's 1000-step integral, rasteriser edge rules at tile seams).
TOLERANCES = {
    "default": (6, 0.005),
    "austria_grossglockner": (6, 0.005),
    "austria_karwendel": (6, 0.005),
    "overlays": (8, 0.01),    # id-hash overlays flip whole triangles at seams
    "normal_mode_fragment": (8, 0.01),
}


def load_golden(name: str) -> np.ndarray | None:
    path = GOLDEN_DIR / f"{name}.png"
    if not path.exists():
        return None
    return np.asarray(Image.open(path).convert("RGB"))


def compare(actual: np.ndarray, expected: np.ndarray, tolerance: int) -> tuple[float, int]:
    """(fraction of pixels with a channel off by more than ``tolerance``, max channel error)."""
    diff = np.abs(actual.astype(np.int16) - expected.astype(np.int16))
    bad = (diff > tolerance).any(axis=-1)
    return float(bad.mean()), int(diff.max())


def _write_diff(name: str, actual: np.ndarray, expected: np.ndarray | None) -> Path:
    OUTPUT_DIR.mkdir(parents=True, exist_ok=True)
    Image.fromarray(actual).save(OUTPUT_DIR / f"{name}.actual.png")
    if expected is not None and expected.shape == actual.shape:
        Image.fromarray(expected).save(OUTPUT_DIR / f"{name}.expected.png")
        diff = np.abs(actual.astype(np.int16) - expected.astype(np.int16)).max(axis=-1)
        scaled = np.clip(diff * 8, 0, 255).astype(np.uint8)
        Image.fromarray(scaled).save(OUTPUT_DIR / f"{name}.diff.png")
    return OUTPUT_DIR


def check_golden(name: str, actual: np.ndarray, table_key: str | None = None) -> None:
    tolerance, allowed = TOLERANCES[table_key or name]
    if REGENERATE:
        GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
        Image.fromarray(actual).save(GOLDEN_DIR / f"{name}.png", optimize=True)
        return
    expected = load_golden(name)
    if expected is None:
        where = _write_diff(name, actual, None)
        pytest.fail(f"no golden {name}.png (render written to {where}); "
                    "regenerate with SHADERKIT_REGEN_GOLDENS=1", pytrace=False)
    if expected.shape != actual.shape:
        where = _write_diff(name, actual, expected)
        pytest.fail(f"{name}: size {actual.shape} != golden {expected.shape} (see {where})", pytrace=False)
    fraction, worst = compare(actual, expected, tolerance)
    if fraction > allowed:
        where = _write_diff(name, actual, expected)
        pytest.fail(f"{name}: {fraction:.2%} of pixels differ by more than {tolerance}/255 "
                    f"(allowed {allowed:.2%}, worst {worst}); actual/expected/diff in {where}",
                    pytrace=False)


# -- fixtures shared by the pipeline tests (imported into each test module) ------------------------
# pytest finds a fixture only in the test module's namespace (or a conftest), with every fixture
# it depends on: ``from .pipeline_support import *`` brings a test of the embedded pipeline the
# four it needs (each importing module keeps its own session instances, as explicit imports do).
__all__ = ["embedded_pipeline", "embedded_source", "gl_ok", "shared_cache"]

SMALL = (160, 90)


@pytest.fixture
def gl_ok(gl_context):
    """Every GL test starts and ends without a pending GL error."""
    assert gl_context.error == "GL_NO_ERROR"
    yield gl_context
    assert gl_context.error == "GL_NO_ERROR"


@pytest.fixture(scope="session")
def shared_cache(gl_context):
    from shaderkit.renderer.gpu.pipeline import DEFAULT_MANIFEST
    from shaderkit.renderer.gpu.program_cache import ProgramCache

    cache = ProgramCache(gl_context, DEFAULT_MANIFEST)
    yield cache
    cache.release()


@pytest.fixture(scope="session")
def embedded_source(jacksboro):
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    return DemTileSource(jacksboro)


@pytest.fixture(scope="session")
def embedded_pipeline(gl_context, shared_cache, embedded_source):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    pipeline = Pipeline(gl_context, embedded_source, cache=shared_cache)
    yield pipeline
    pipeline.release()  # leaves the session cache alone


class SourceWrapper:
    """A tile source that passes another one's tiles through ``changed(data)``."""

    def __init__(self, source):
        self.source = source
        self.coverage = source.coverage
        self.max_zoom = source.max_zoom
        self.name = source.name

    def changed(self, data):
        return data

    def fetch(self, tile):
        return self.changed(self.source.fetch(tile))

    def height_range(self, tile):
        return self.source.height_range(tile)


class MasksDropped(SourceWrapper):
    """A tile source with every ``valid`` mask dropped: its tiles upload as R16UI (G reads 0, all
    valid), so the heights clamped beyond a DEM's edge are drawn again, as before issue 15 item
    3b cut them (test_data_edge; scenes that need terrain reaching far past the small embedded DEM)."""

    def changed(self, data):
        from shaderkit.renderer.terrain.tiledata import TileData

        return TileData(data.tile, data.height_rgb, data.ortho, None)


def default_camera(size=SMALL):
    from shaderkit.renderer.scene.presets import DEFAULT_PRESET, preset_camera

    return preset_camera(DEFAULT_PRESET, size)


def analytic_dem(f, lat0: float, lon0: float, half_lon: float, half_lat: float, cell_deg: float, name: str):
    """DEM over lon0 +- half_lon, lat0 +- half_lat of h = f(x, y), x, y local metres from (lat0, lon0)."""
    import math

    from shaderkit.renderer.terrain.dem import dem_from_arrays
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS

    cols, rows = int(round(2 * half_lon / cell_deg)), int(round(2 * half_lat / cell_deg))
    lon = lon0 - half_lon + cell_deg * (np.arange(cols) + 0.5)
    lat = lat0 + half_lat - cell_deg * (np.arange(rows) + 0.5)  # row 0 = north
    x = np.radians(lon - lon0)[None, :] * EARTH_RADIUS * math.cos(math.radians(lat0))
    y = np.radians(lat - lat0)[:, None] * EARTH_RADIUS
    heights = np.broadcast_to(f(x, y), (rows, cols)).astype(np.float32)
    return dem_from_arrays({"elevation": heights, "xmin": lon0 - half_lon, "xmax": lon0 + half_lon,
                            "ymin": lat0 - half_lat, "ymax": lat0 + half_lat}, name=name, crs="EPSG:4326")


# the shadow methods the analytic-scene tests judge: the CSM with every named fix (render
# --shadows fixed, at a 2048 map), and the ray march at a 1024 heightmap
def _fixed_shadows():
    from shaderkit.renderer.scene.settings import set_fields

    return {"csm": {**set_fields("shadows", "fixed"), "shadow_map_size": 2048},
            "raymarch": {**set_fields("shadows", "raymarch"), "heightmap_size": 1024}}


SHADOW_METHODS = _fixed_shadows()
