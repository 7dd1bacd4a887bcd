"""renderer: the moderngl deferred terrain renderer.  This file imports nothing (no GL at import).

The data layer (pure numpy, no GL)::

    GeoTIFF / NPZ (dem) --> DemTileSource (demtiles): lazy 65x65 Mercator tiles, LRU-cached
    tile folder, HTTP server + disk cache (tilesource) ----+
                                                            +--> TileData (height RGB, ortho, valid)
    camera + presets --> select_tiles (selection) ---------+        |
       (float64, camera-relative)    quadtree, frustum,              +--> albedo: ortho, else
                                     front to back, stats            |    hypsometric tint
                                                                     v
                                                 GPU passes (gl*, passes*, pipeline*)
                                                                     |
    encoding (octahedral normals, hash colours, steepness)  <--------+ references for the shaders
    picking (read-back distance codes -> world point, lat/lon/alt) <-+

Modules: ``geo`` (Web Mercator, TMS), ``heights`` (tile encoding), ``dem``, ``demtiles``,
``tilesource``, ``tiledata``, ``albedo``, ``camera``, ``presets``, ``selection``, ``encoding``,
``picking``, ``errors``; ``sun`` (sun position) and ``urlstate`` (scene state in the URL).
"""
