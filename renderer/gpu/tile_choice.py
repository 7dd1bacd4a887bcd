"""Which tiles a frame draws: the selection fetched (blocking), streamed from a TileLoader with
loaded ancestors standing in (coarse first: a tile that would be a hole has its ancestor
``STAND_IN_LEVELS`` up loaded ahead of the details, without the apron), and the fall-back to the nearest stored ancestor for tile folders
and servers that lack zooms.  A mixin of ``Pipeline`` (it reads ``source``, ``loader`` and
``fetch_workers``; the pipeline's loader runs ``fetch_workers + STAND_IN_WORKERS`` workers)."""

from __future__ import annotations

import math

import numpy as np

from shaderkit.renderer.scene.camera import Camera
from shaderkit.renderer.scene.selection import select_tiles
from shaderkit.renderer.scene.settings import RenderSettings
from shaderkit.renderer.terrain.geo import tile_bounds
from shaderkit.renderer.terrain.tilesource import fetch_all

STAND_IN_LEVELS = 2   # streaming: a hole's ancestor this many zooms up is loaded first (0: off)
# streaming: loader workers beyond the blocking fetch's ``fetch_workers``, for the stand-ins it
# does not fetch, so they do not delay the details (0.3 s per fetch, 320x180, blocking 2.2-2.3 s:
# the streamed cold start completed in 2.5 s with 0 more, 2.2 s with 1, 1.9-2.0 s with 2)
STAND_IN_WORKERS = 2


class TileChoice:
    def _selected(self, camera: Camera, settings: RenderSettings):
        sort = "sw_corner" if settings.sort == "off" else settings.sort
        selection = select_tiles(camera, quality=settings.quality, source=self.source, sort=sort,
                                 max_tiles=settings.max_tiles)
        ids = list(selection.tiles)
        if settings.sort == "off":  # the unsorted baseline: a seeded random order
            np.random.default_rng(0).shuffle(ids)
        return selection, ids

    def select(self, camera: Camera, settings: RenderSettings):
        selection, ids = self._selected(camera, settings)
        fetched = fetch_all(self.source, ids, workers=self.fetch_workers)
        if getattr(self.source, "coverage", None) is None and any(d.empty for d in fetched.values()):
            ids, fetched = self._fall_back(ids, fetched, camera)
        return selection, [fetched[t] for t in ids if not fetched[t].empty]

    def select_streaming(self, camera: Camera, settings: RenderSettings):
        """The streaming frame's tiles, with no I/O: ``(selection, tiles, known, missing)``.
        The selected tiles are asked of the loader; one not loaded yet is stood in for by its
        nearest loaded ancestor (drawn once; where loaded children overlap it, the depth test
        decides).  ``missing``: tiles this frame lacks (0: the blocking frame's tiles, in its order)."""
        from shaderkit.renderer.terrain.geo import TileId

        loader = self.loader
        loader.raise_error()
        selection, ids = self._selected(camera, settings)
        ids = [TileId(*t) for t in ids]
        # coarse first (as the original's quadtree): a wanted tile with no loaded ancestor would
        # be a hole, so its ancestor STAND_IN_LEVELS up is asked for ahead of every selected tile
        # (one fetch covers up to 4 ** STAND_IN_LEVELS of them, loaded without the apron: no
        # neighbour fetched); the details follow
        loader.request(ids, coarse=self._coarse_first(ids))
        complete_coverage = getattr(self.source, "coverage", None) is not None
        drawn, known, seen = [], {}, set()
        missing = 0
        coarse_textures = self._coarse_textures()

        def use(tile, entry):
            if tile not in seen:
                seen.add(tile)
                coarse = len(entry) > 2 and entry[2]
                if coarse:
                    coarse_textures.add(tile)
                elif tile in coarse_textures:   # its stand-in texture goes: uploaded again with the apron
                    coarse_textures.discard(tile)
                    self.textures.drop(tile)
                drawn.append(entry[0])
                if coarse:   # its neighbours None (extrapolated) only where no loaded tile has them
                    for key, value in entry[1].items():
                        known.setdefault(key, value)
                else:
                    known.update(entry[1])

        def stand_in(tile):  # the nearest loaded, non-empty ancestor (the first unknown one asked for)
            asked = False
            while tile.z > 0:
                tile = tile.parent()
                entry = loader.stand_in(tile)
                if entry is None and not asked and not complete_coverage:
                    loader.add(tile)
                    asked = True
                if entry is not None and not entry[0].empty:
                    return tile, entry
            return None

        empties = {}
        for tile in ids:
            entry = loader.get(tile)
            if entry is not None and not entry[0].empty:
                use(tile, entry)
                continue
            if entry is not None and complete_coverage:
                continue  # an empty tile of a DEM: no data there (as the blocking frame)
            if entry is None:
                missing += 1
                found = stand_in(tile) if tile.z > 0 else None
            else:  # an empty tile of a folder or server: the nearest ancestor with data (_fall_back)
                found = stand_in(tile)
                empties[tile] = entry[0]
                # an empty stand-in counts as loaded (no apron in it)
                if any(loader.stand_in(a) is None for a in _ancestors(tile, found and found[0])):
                    missing += 1   # an ancestor between is not loaded yet
                elif found is not None and found[1][2]:   # the ancestor drawn in the end: with its apron
                    loader.add(found[0])
                    missing += 1
            if found is not None:
                use(*found)
        if empties and not missing:  # complete: the blocking frame's fall-back, from memory
            fetched = {t: loader.get(t)[0] for t in ids}
            for tile in empties:
                a = tile
                while a.z > 0:
                    a = a.parent()
                    entry = loader.stand_in(a)
                    if entry is None:
                        break
                    fetched[a] = entry[0]
            order, _ = self._fall_back(ids, fetched, camera)
            drawn, known = [], {}
            for tile in order:   # each loaded with its apron (the stand-ins drawn were asked again)
                entry = loader.get(tile) or loader.stand_in(tile)
                if tile in coarse_textures:
                    coarse_textures.discard(tile)
                    self.textures.drop(tile)
                drawn.append(entry[0])
                known.update(entry[1])
        return selection, drawn, known, missing

    def _coarse_textures(self) -> set:
        """Tiles whose cached textures are a stand-in's (uploaded without the apron)."""
        return self.__dict__.setdefault("_coarse_texture_tiles", set())

    def full_textures(self, tiles) -> None:
        """Tiles about to be drawn as themselves (a blocking frame): a stand-in's texture goes."""
        coarse = self._coarse_textures()
        for data in tiles:
            if data.tile in coarse:
                coarse.discard(data.tile)
                self.textures.drop(data.tile)

    def _coarse_first(self, ids) -> list:
        """For each wanted tile not loaded and with no loaded ancestor (a hole on screen now): its
        ancestor ``STAND_IN_LEVELS`` up (or the root), unloaded, deduplicated, in ``ids``' order."""
        loader = self.loader
        out = {}
        if STAND_IN_LEVELS <= 0:   # off: holes wait for their own tiles (before issue 16's leftovers)
            return []
        for tile in ids:
            if tile.z == 0 or loader.get(tile) is not None:
                continue
            ancestor, covered, level = tile, False, None
            while ancestor.z > 0:
                ancestor = ancestor.parent()
                entry = loader.stand_in(ancestor)
                if entry is not None and not entry[0].empty:
                    covered = True
                    break
                if level is None and (tile.z - ancestor.z >= STAND_IN_LEVELS or ancestor.z == 0):
                    level = ancestor
            if not covered and level is not None and loader.stand_in(level) is None:
                out.setdefault(level, None)
        return list(out)

    def _fall_back(self, ids, fetched, camera):
        """Tile folders and servers may lack zooms: draw the nearest ancestor that exists instead
        of a hole, and none of its descendants (as the original does while children load).
        Sources that declare a coverage (DEMs) are complete: an empty tile there has no data."""
        def fetch(tile):
            if tile not in fetched:
                fetched[tile] = self.source.fetch(tile)
            return fetched[tile]

        def under(tile, ancestor):
            shift = tile.z - ancestor.z
            return shift > 0 and (tile.x >> shift, tile.y >> shift) == (ancestor.x, ancestor.y)

        drawn = {t for t in ids if not fetched[t].empty}
        for tile in (t for t in ids if fetched[t].empty):
            if any(under(tile, d) for d in drawn):
                continue  # an ancestor already stands in
            ancestor = tile
            while ancestor.z > 0 and fetch(ancestor).empty:
                ancestor = ancestor.parent()
            if not fetch(ancestor).empty:  # else no data anywhere above: a true hole
                drawn = {t for t in drawn if not under(t, ancestor)} | {ancestor}
        eye = camera.position

        def sw_distance(tile):
            b = tile_bounds(tile)
            return math.hypot(b.xmin - eye[0], b.ymin - eye[1])
        return sorted(drawn, key=sw_distance), fetched


def _ancestors(tile, ancestor=None):
    """The tiles strictly between ``tile`` and its ``ancestor`` (None: every ancestor, the root too)."""
    out = []
    stop = -1 if ancestor is None else ancestor.z
    while tile.z > 0 and tile.z - 1 > stop:
        tile = tile.parent()
        out.append(tile)
    return out


def same_zoom_neighbours(tile):
    """The tile's edge neighbours at its zoom (those that exist)."""
    from shaderkit.renderer.terrain.apron import neighbour_ids

    return [n for n in neighbour_ids(tile).values() if n is not None]
