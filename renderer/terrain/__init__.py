"""terrain: elevation data as 65 x 65 Web Mercator height tiles; numpy only, never GL.

    GeoTIFF / NPZ (dem) --> DemTileSource (demtiles): lazy tiles, LRU-cached (lru)
    tile folder, HTTP server + disk cache (tilesource) --+--> TileData (tiledata): height RGB
                                                          |   (heights: the original encoding),
                                                          |   ortho photo, valid
                                                          +--> albedo: ortho, else hypsometric tint
    geo: Web Mercator world space and the TMS tile grid, under all of it
"""
