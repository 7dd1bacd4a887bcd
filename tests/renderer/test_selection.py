"""Tile selection: refinement rule, culling, zoom cap, front-to-back order, stats."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.scene.camera import Camera
from shaderkit.renderer.scene.presets import preset_camera
from shaderkit.renderer.scene.selection import (
    DEFAULT_HEIGHT_RANGE,
    TRIANGLES_PER_TILE,
    box_distance,
    box_in_frustum,
    select_tiles,
    tile_aabb,
)
from shaderkit.renderer.terrain.geo import TileId, tile_bounds, tile_width


def naive_selection(camera: Camera, quality: float, max_zoom: int, height_range=None, coverage=None):
    """The rule of REFERENCE section 1, written plainly and recursively (the oracle)."""
    planes = camera.frustum_planes()
    threshold = 1.0 / quality
    scale = camera.viewport[1] * 0.5 / math.tan(math.radians(camera.fov_deg) / 2)
    leaves = []

    def visit(tile):
        if coverage is not None and not tile_bounds(tile).intersects(coverage):
            return
        lo, hi = tile_aabb(tile, (height_range(tile) if height_range else None) or DEFAULT_HEIGHT_RANGE)
        visible = box_in_frustum(planes, lo - camera.position, hi - camera.position)
        d = box_distance(camera.position, lo, hi)
        size_px = math.inf if d == 0 else scale * math.sqrt(2) * tile_width(tile.z) / 256 / d
        if tile.z < max_zoom and visible and size_px >= threshold:
            for child in tile.children():
                visit(child)
        elif visible:
            leaves.append(tile)

    visit(TileId(0, 0, 0))
    return set(leaves)


@pytest.mark.parametrize("name", ["grossglockner", "karwendel", "stephansdom", "grossglockner_topdown"])
def test_matches_the_plain_recursive_rule(name):
    cam = preset_camera(name, (640, 360))
    selection = select_tiles(cam, quality=0.5)
    assert set(selection.tiles) == naive_selection(cam, 0.5, 18)
    assert not selection.stats.budget_exhausted


def test_more_tiles_at_higher_quality():
    cam = preset_camera("grossglockner")
    counts = [select_tiles(cam, quality=q).stats.drawn for q in (0.125, 0.25, 0.5, 1.0, 2.0)]
    assert counts == sorted(counts) and counts[0] < counts[-1] / 4


def test_culling():
    cam = preset_camera("karwendel")
    selection = select_tiles(cam, quality=0.5)
    assert selection.stats.culled > 0
    planes = cam.frustum_planes()
    for tile in selection.tiles:
        lo, hi = tile_aabb(tile, DEFAULT_HEIGHT_RANGE)
        assert box_in_frustum(planes, lo - cam.position, hi - cam.position)
    # turn around: the tiles behind the camera were not drawn, and now they are (tiles whose box
    # reaches the camera are visible both ways, so look at those further than 5 km)
    back = Camera(cam.position, 2 * cam.position - cam.target, cam.viewport)
    turned = select_tiles(back, quality=0.5)

    def far_tiles(c, tiles):
        out = set()
        for t in tiles:
            lo, hi = tile_aabb(t, DEFAULT_HEIGHT_RANGE)
            if box_distance(c.position, lo, hi) > 5000:
                centre = (lo + hi) / 2 - c.position
                assert centre[:2] @ c.forward[:2] > 0  # in front of the camera that drew it
                out.add(t)
        return out

    front, behind = far_tiles(cam, selection.tiles), far_tiles(back, turned.tiles)
    assert front and behind and not (front & behind)


def test_front_to_back_order():
    cam = preset_camera("grossglockner")
    selection = select_tiles(cam, quality=0.5)
    keys = [math.hypot(tile_bounds(t).xmin - cam.position[0], tile_bounds(t).ymin - cam.position[1])
            for t in selection.tiles]
    assert keys == sorted(keys) and list(selection.sort_keys) == pytest.approx(keys)
    nearest = select_tiles(cam, quality=0.5, sort="nearest")
    assert set(nearest.tiles) == set(selection.tiles)
    assert list(nearest.sort_keys) == sorted(nearest.sort_keys)
    assert nearest.sort_keys[0] == 0.0  # the camera stands inside the first tile's box


def test_zoom_cap_stats_and_budget():
    cam = preset_camera("stephansdom_closeup")
    full = select_tiles(cam, quality=0.5)
    assert full.stats.deepest_zoom == 18
    capped = select_tiles(cam, quality=0.5, max_zoom=12)
    assert max(t.z for t in capped.tiles) == 12 and capped.stats.drawn < full.stats.drawn
    s = full.stats
    assert s.triangles == s.drawn * TRIANGLES_PER_TILE == s.drawn * 8704
    assert sum(s.per_zoom.values()) == s.drawn and "triangles" in s.summary()
    budget = select_tiles(preset_camera("grossglockner"), quality=2.0, max_tiles=100)
    assert budget.stats.budget_exhausted and budget.stats.drawn + budget.stats.culled <= 100
    # with the budget spent on the largest errors first, the nearest tiles are still the finest
    assert budget.tiles[0].z == max(t.z for t in budget.tiles)


def test_source_height_ranges_and_coverage(austria_source):
    cam = preset_camera("grossglockner")
    selection = select_tiles(cam, quality=0.5, source=austria_source)
    assert selection.stats.deepest_zoom <= austria_source.max_zoom == 11
    assert selection.stats.outside_coverage > 0
    assert all(tile_bounds(t).intersects(austria_source.coverage) for t in selection.tiles)
    assert set(selection.tiles) == naive_selection(cam, 0.5, 11, austria_source.height_range,
                                                   austria_source.coverage)
    # a tight real height range never culls what the conservative default keeps in view
    default = select_tiles(cam, quality=0.5, max_zoom=11, coverage=austria_source.coverage)
    assert selection.stats.drawn <= default.stats.drawn


def test_tile_aabb_uses_the_latitude_scale():
    lo, hi = tile_aabb(TileId(10, 548, 664), (1000.0, 3000.0))
    assert 1000 / math.cos(math.radians(46.9)) < lo[2] < 1000 / math.cos(math.radians(47.3))
    assert hi[2] == pytest.approx(3000 / math.cos(math.radians(47.27)), rel=2e-3)
    assert box_distance(np.array([0.0, 0.0, 0.0]), np.array([1.0, 2.0, 2.0]), np.array([5.0, 5.0, 5.0])) == 3.0


@pytest.mark.parametrize("kwargs, match", [
    ({"quality": 0}, "quality"), ({"quality": -1}, "quality"), ({"quality": math.nan}, "quality"),
    ({"max_zoom": 31}, "max_zoom"), ({"sort": "random"}, "sort"), ({"max_tiles": 0}, "max_tiles"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(UsageError, match=match):
        select_tiles(preset_camera("wien"), **kwargs)
