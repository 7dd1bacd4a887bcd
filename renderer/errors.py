"""Errors of the terrain data layer, as subclasses of the toolchain's one hierarchy.

Each mixes in the matching builtin (``FileNotFoundError``, ``ConnectionError``, ...) so callers may
catch either, keeps its structured fields as attributes and its human text in ``str()``.
"""

from __future__ import annotations

from shaderkit.errors import ShaderkitError, SourceReadError, UsageError

__all__ = [
    "UsageError", "DemNotFoundError", "DemFormatError", "DemCrsError", "NoDataTileError",
    "TileFormatError", "TileServerError", "EmbeddedDemUnavailableError", "DistanceRangeError",
]


class DemNotFoundError(SourceReadError, FileNotFoundError):
    """The DEM file does not exist."""

    def __init__(self, path):
        super().__init__(f"{path}: DEM file not found")
        self.path = str(path)


class DemFormatError(SourceReadError):
    """The file exists but is not a DEM this reader understands (layout, sample type, keys)."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = str(path)
        self.reason = reason


class DemCrsError(DemFormatError):
    """The DEM has no coordinate reference system, or one that is not supported."""


class EmbeddedDemUnavailableError(SourceReadError):
    """The embedded default DEM ships with matplotlib, which is not installed."""


class NoDataTileError(ShaderkitError, LookupError):
    """Every height sample of the tile falls on nodata or outside the DEM."""

    def __init__(self, tile, source: str):
        super().__init__(f"tile {tile} has no data in {source}")
        self.tile = tile
        self.source = source


class TileFormatError(SourceReadError):
    """A tile file or response is not a valid height PNG / ortho JPEG."""

    def __init__(self, where: str, reason: str):
        super().__init__(f"{where}: {reason}")
        self.where = where
        self.reason = reason


class TileServerError(ShaderkitError, ConnectionError):
    """The tile server is down, timed out or answered with an error other than 404."""

    def __init__(self, url: str, reason: str, status: int | None = None):
        super().__init__(f"{url}: {reason}")
        self.url = url
        self.reason = reason
        self.status = status


class DistanceRangeError(UsageError):
    """A distance outside what a read-back encoding can represent (strict encoding only)."""
