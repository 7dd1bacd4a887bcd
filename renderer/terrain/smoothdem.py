"""The test DEM: ``smooth_heights`` written as a large tiled, compressed GeoTIFF block by block
(``write_smooth_dem``), the large-DEM case of the tests and ``bench tiles``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .rasterfile import load_rasterio


def smooth_heights(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A smooth test terrain (metres, 300..3300) of projected coordinates in metres."""
    return (1800.0 + 700.0 * np.sin(x / 9000.0) * np.cos(y / 11000.0)
            + 500.0 * np.sin((x + y) / 23000.0) + 300.0 * np.cos(x / 3100.0 - y / 4700.0)).astype(np.float32)


def write_smooth_dem(path, *, size: int = 20000, cell: float = 10.0, crs: str = "EPSG:32633",
                     west: float = 220000.0, north: float = 5320000.0, block: int = 512,
                     compress: str = "deflate") -> Path:
    """A tiled, compressed GeoTIFF of ``smooth_heights``, written block by block (bounded memory):
    the large-DEM case of the tests and ``bench tiles``.  Default: 20,000^2 cells of 10 m in UTM 33N
    (200 x 200 km around Grossglockner)."""
    rasterio = load_rasterio()
    from affine import Affine
    from rasterio.windows import Window

    path = Path(path)
    profile = dict(driver="GTiff", width=size, height=size, count=1, dtype="float32", crs=crs,
                   transform=Affine(cell, 0.0, west, 0.0, -cell, north), tiled=True, blockxsize=block,
                   blockysize=block, compress=compress, predictor=3, nodata=-9999.0, BIGTIFF="IF_SAFER")
    with rasterio.open(path, "w", **profile) as dst:
        for r in range(0, size, block):
            h = min(block, size - r)
            ys = north - (r + np.arange(h) + 0.5) * cell
            for c in range(0, size, block):
                w = min(block, size - c)
                xs = west + (c + np.arange(w) + 0.5) * cell
                dst.write(smooth_heights(xs[None, :], ys[:, None]), 1, window=Window(c, r, w, h))
    return path
