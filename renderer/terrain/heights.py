"""Height tiles in the original encoding (REFERENCE.md section 1).

raw = round(8 * h) (1/8 m steps, 0 .. 8191.875 m), R = raw >> 8, G = raw & 255, B = 0, stored as
an RGB PNG of 65 x 65 (64 cells plus the shared border row/column; older tiles are 64 x 64).
Row 0 is the north edge.  Heights below 0 m or above 8191.875 m cannot be stored and clamp.

No-data flag (ours): the original writes B = 0 and reads only R and G (raw = R * 256 + G; the
tiles in ../shared/data/alpine_tiles have B = 0 everywhere).  Our writers (the pyramid builder,
the server's DEM tiles, tile folder caches) put B = NODATA_B (255) on a sample whose height was
extrapolated over no data (TileData.valid False) and B = 0 elsewhere, so a tile without no data
is byte-for-byte the original's, and the original's readers decode a flagged tile unchanged.
``valid_from_rgb`` reads the flag back (valid = B == 0; None when every sample is valid).
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, UnidentifiedImageError

from shaderkit.renderer.errors import TileFormatError, UsageError

TILE_SIZE = 65
LEGACY_TILE_SIZE = 64
HEIGHT_STEP = 1.0 / 8.0
MAX_HEIGHT = 65535 * HEIGHT_STEP  # 8191.875 m


def heights_to_raw(heights_m) -> np.ndarray:
    """Metres -> uint16 raw codes, rounded to nearest, clamped to the representable range."""
    h = np.asarray(heights_m, dtype=np.float64)
    if not np.all(np.isfinite(h)):
        raise UsageError("heights to encode must be finite (fill nodata before encoding)")
    return np.clip(np.rint(h * 8.0), 0, 65535).astype(np.uint16)


def raw_to_rgb(raw) -> np.ndarray:
    raw = np.asarray(raw, dtype=np.uint16)
    rgb = np.zeros(raw.shape + (3,), dtype=np.uint8)
    rgb[..., 0] = raw >> 8
    rgb[..., 1] = raw & 255
    return rgb


NODATA_B = 255


def with_nodata_flag(rgb, valid) -> np.ndarray:
    """The height tile with B = NODATA_B where ``valid`` is False, 0 elsewhere (a copy); ``valid``
    None (all real) gives B = 0: the original's bytes."""
    rgb = np.array(rgb, dtype=np.uint8, copy=True)
    rgb[..., 2] = 0
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != rgb.shape[:2]:
            raise UsageError(f"valid mask {valid.shape} does not match the tile {rgb.shape[:2]}")
        rgb[..., 2][~valid] = NODATA_B
    return rgb


def valid_from_rgb(rgb) -> np.ndarray | None:
    """The no-data flag of a height tile: bool (H, W), True where B == 0; None when all are valid
    (the original's tiles, B = 0 everywhere)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        return None
    valid = rgb[..., 2] == 0
    return None if valid.all() else valid


def split_nodata_flag(rgb) -> tuple[np.ndarray, np.ndarray | None]:
    """A read tile -> (its heights in the original's bytes, B = 0; its valid mask or None)."""
    valid = valid_from_rgb(rgb)
    if valid is None:
        return rgb, None
    rgb = np.array(rgb, dtype=np.uint8, copy=True)
    rgb[..., 2] = 0
    return rgb, valid


def encode_heights(heights_m) -> np.ndarray:
    """Metres (H, W) -> RGB uint8 (H, W, 3) in the original encoding."""
    return raw_to_rgb(heights_to_raw(heights_m))


def rgb_to_raw(rgb) -> np.ndarray:
    """RGB(A) uint8 (H, W, 3|4) -> uint16 raw = R * 256 + G (B and A are ignored)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] not in (3, 4) or rgb.dtype != np.uint8:
        raise UsageError(f"height tile must be uint8 (H, W, 3) RGB, got {rgb.dtype} {rgb.shape}")
    return (rgb[..., 0].astype(np.uint16) << 8) | rgb[..., 1].astype(np.uint16)


def decode_heights(rgb) -> np.ndarray:
    """RGB uint8 (H, W, 3) -> metres as float32 (exact: every code is a multiple of 1/8)."""
    return rgb_to_raw(rgb).astype(np.float32) * np.float32(HEIGHT_STEP)


def _check_tile_shape(rgb: np.ndarray, where: str) -> None:
    h, w = rgb.shape[:2]
    if h != w or h not in (TILE_SIZE, LEGACY_TILE_SIZE):
        raise TileFormatError(where, f"height tile is {w} x {h}, expected 65 x 65 (or legacy 64 x 64)")


def read_height_png(data: bytes, where: str = "<bytes>") -> np.ndarray:
    """PNG bytes -> RGB uint8 (65, 65, 3) (or (64, 64, 3) for legacy tiles)."""
    try:
        with Image.open(io.BytesIO(data)) as image:
            if image.format != "PNG":
                raise TileFormatError(where, f"height tile is {image.format}, expected PNG")
            rgb = np.asarray(image.convert("RGB"))
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise TileFormatError(where, f"not a readable PNG ({err})") from None
    _check_tile_shape(rgb, where)
    return rgb


def write_height_png(rgb) -> bytes:
    """RGB uint8 (H, W, 3) -> PNG bytes (lossless, so the codes survive exactly)."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    _check_tile_shape(rgb, "<height tile>")
    out = io.BytesIO()
    Image.fromarray(rgb, "RGB").save(out, format="PNG", optimize=False)
    return out.getvalue()


def read_ortho_image(data: bytes, where: str = "<bytes>") -> np.ndarray:
    """JPEG/PNG bytes -> RGB uint8 (H, W, 3) (256 x 256 for the original's tiles)."""
    try:
        with Image.open(io.BytesIO(data)) as image:
            rgb = np.asarray(image.convert("RGB"))
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise TileFormatError(where, f"not a readable image ({err})") from None
    if rgb.shape[0] < 1 or rgb.shape[0] != rgb.shape[1]:
        raise TileFormatError(where, f"ortho tile is {rgb.shape[1]} x {rgb.shape[0]}, expected square")
    return rgb


def write_ortho_jpeg(rgb, quality: int = 90) -> bytes:
    out = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(out, format="JPEG",
                                                                            quality=quality)
    return out.getvalue()
