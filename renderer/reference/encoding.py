"""numpy references for the G-buffer encodings (REFERENCE.md section 5), to test the GLSL against.

Octahedral normals in 2 x 16 bits (RG16UI):
- ``octahedral_encode_original`` / ``octahedral_decode_original``: the original's code.  When
  folding the lower hemisphere it uses ONE sign for both components (+1 only if x >= 0 and
  y >= 0) and it truncates.  Upper hemisphere: max error about 0.0073 deg; lower hemisphere: the
  quadrants with x < 0 <= y or y < 0 <= x decode mirrored (errors up to 180 deg).
- ``octahedral_encode`` / ``octahedral_decode``: per-component signs, round to nearest; max
  error about 0.0037 deg over the sphere.  A zero or NaN vector encodes +z.
- ``octahedral_encode_precise``: tries the 4 neighbouring codes and keeps the closest.
Pass ``dtype=np.float32`` to evaluate in float32 as a GPU does (codes may then differ by one
where float64 and float32 round differently).

Also: the id hash colour (wrapping uint32) and the steepness overlay bins.
Distance read-back codecs live in ``scene.picking``.
"""

from __future__ import annotations

import numpy as np

_SCALE = 65535.0


def _sign_not_zero(v):
    return np.where(v >= 0.0, 1.0, -1.0).astype(v.dtype)


def _as_vectors(n, dtype) -> np.ndarray:
    n = np.asarray(n, dtype=dtype)
    if n.shape[-1:] != (3,):
        raise ValueError(f"normals must have shape (..., 3), got {n.shape}")
    return n


def octahedral_encode_original(n, dtype=np.float64) -> np.ndarray:
    """The original encoder: one shared sign when folding, truncation.  (..., 3) -> uint16 (..., 2)."""
    n = _as_vectors(n, dtype)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = n / np.sum(np.abs(n), axis=-1, keepdims=True)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    shared = np.where((x >= 0.0) & (y >= 0.0), 1.0, -1.0).astype(dtype)
    lower = z < 0.0
    ex = np.where(lower, (1.0 - np.abs(y)) * shared, x)
    ey = np.where(lower, (1.0 - np.abs(x)) * shared, y)
    e = np.stack([ex, ey], axis=-1) * dtype(0.5) + dtype(0.5)
    with np.errstate(invalid="ignore"):
        return np.clip(np.nan_to_num(e * dtype(_SCALE)), 0, 65535).astype(np.uint16)


def octahedral_decode_original(code, dtype=np.float64) -> np.ndarray:
    """The original decoder (unfolds with one shared sign too)."""
    f = np.asarray(code).astype(dtype) / dtype(_SCALE) * dtype(2.0) - dtype(1.0)
    x, y = f[..., 0], f[..., 1]
    z = 1.0 - np.abs(x) - np.abs(y)
    t = np.clip(-z, 0.0, 1.0)
    shift = np.where((x >= 0.0) & (y >= 0.0), -t, t)
    n = np.stack([x + shift, y + shift, z], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _fold(n, dtype):
    """Unit-or-not normals -> octahedral coordinates in [-1, 1]^2 (zero/NaN -> +z)."""
    n = _as_vectors(n, dtype)
    l1 = np.sum(np.abs(n), axis=-1, keepdims=True)
    ok = (l1 > 0.0) & np.isfinite(l1)  # False for zero, NaN and infinite input
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(ok, n / np.where(ok, l1, 1.0), np.array([0.0, 0.0, 1.0], dtype=dtype))
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    lower = z < 0.0
    ex = np.where(lower, (1.0 - np.abs(y)) * _sign_not_zero(x), x)
    ey = np.where(lower, (1.0 - np.abs(x)) * _sign_not_zero(y), y)
    return np.stack([ex, ey], axis=-1)


def octahedral_encode(n, dtype=np.float64) -> np.ndarray:
    """Correct encoder: per-component signs, round to nearest.  (..., 3) -> uint16 (..., 2)."""
    e = np.clip(_fold(n, dtype) * dtype(0.5) + dtype(0.5), 0.0, 1.0)
    return np.floor(e * dtype(_SCALE) + dtype(0.5)).astype(np.uint16)


def octahedral_decode(code, dtype=np.float64) -> np.ndarray:
    """Correct decoder.  uint16 (..., 2) -> unit normals (..., 3)."""
    f = np.asarray(code).astype(dtype) / dtype(_SCALE) * dtype(2.0) - dtype(1.0)
    x, y = f[..., 0], f[..., 1]
    z = 1.0 - np.abs(x) - np.abs(y)
    t = np.clip(-z, 0.0, 1.0)
    n = np.stack([x - _sign_not_zero(x) * t, y - _sign_not_zero(y) * t, z], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def octahedral_encode_precise(n) -> np.ndarray:
    """Of the 4 codes around the exact octahedral point, the one that decodes closest to ``n``."""
    n = _as_vectors(n, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = n / np.linalg.norm(n, axis=-1, keepdims=True)
    unit = np.where(np.isfinite(unit), unit, np.array([0.0, 0.0, 1.0]))
    e = np.clip(_fold(n, np.float64) * 0.5 + 0.5, 0.0, 1.0) * _SCALE
    base = np.minimum(np.floor(e), 65534.0)
    best = np.floor(e + 0.5).astype(np.uint16)
    best_dot = np.sum(octahedral_decode(best) * unit, axis=-1)
    for dx in (0.0, 1.0):
        for dy in (0.0, 1.0):
            cand = (base + np.array([dx, dy])).astype(np.uint16)
            dot = np.sum(octahedral_decode(cand) * unit, axis=-1)
            better = dot > best_dot
            best = np.where(better[..., None], cand, best)
            best_dot = np.where(better, dot, best_dot)
    return best


def angle_deg(a, b) -> np.ndarray:
    """Angle between vectors (..., 3), robust for tiny angles (atan2 of |a x b| and a . b)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(a * b, axis=-1)))


def fibonacci_sphere(count: int) -> np.ndarray:
    """``count`` unit vectors spread evenly over the sphere (deterministic)."""
    i = np.arange(count, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / count
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


# ---- id hash colour -------------------------------------------------------------------------

def id_hash(a) -> np.ndarray:
    """The original's integer hash on wrapping uint32 (negative ints wrap like a GLSL uint())."""
    values = np.asarray(a)
    if values.dtype.kind not in "iu":
        raise TypeError(f"id_hash takes integers, got {values.dtype}")
    # 1-d arrays: array arithmetic wraps silently, numpy scalars would warn on overflow
    x = np.atleast_1d((values.astype(np.int64) & 0xFFFFFFFF).astype(np.uint32))
    u = np.uint32
    b = (x + u(2127912214)) + (x << u(12))
    b = (b ^ u(3345072700)) ^ (b >> u(19))
    b = (b + u(374761393)) + (b << u(5))
    b = (b + u(3551683692)) ^ (b << u(9))
    b = (b + u(4251993797)) + (b << u(3))
    b = (b ^ u(3042660105)) ^ (b >> u(16))
    return b.reshape(values.shape)


def hash_colour(a) -> np.ndarray:
    """(b & 255, (b >> 8) & 255, (b >> 16) & 255) / 255 as float64 (..., 3)."""
    b = id_hash(a)
    return np.stack([b & 255, (b >> 8) & 255, (b >> 16) & 255], axis=-1).astype(np.float64) / 255.0


# ---- steepness overlay ----------------------------------------------------------------------

STEEPNESS_COLOURS = np.array([
    (254, 249, 249), (51, 249, 49), (242, 228, 44), (255, 169, 45), (255, 48, 45),
    (255, 79, 249), (183, 69, 253), (135, 44, 253), (49, 49, 253)], dtype=np.uint8)
STEEPNESS_FADE_DISTANCE = 20000.0


def steepness_bin(normal_z, clamp: bool = True) -> np.ndarray:
    """bin = int((1 - n.z) * 8 + 0.5).  The original does not clamp: n.z <= -0.0625 gives bin >= 9,
    an out-of-bounds index; ``clamp=True`` (as shaders/overlay_steepness.glsl) limits it to 8."""
    steep = 1.0 - np.asarray(normal_z, dtype=np.float64)
    bins = np.trunc(steep * 8.0 + 0.5).astype(np.int64)  # GLSL int() truncates towards zero
    return np.clip(bins, 0, 8) if clamp else bins


def steepness_overlay(normal, distance) -> np.ndarray:
    """RGBA float64 (..., 4): the bin colour, alpha fading linearly to 0 at 20 km (0 for sky, d < 0)."""
    normal = np.asarray(normal, dtype=np.float64)
    d = np.asarray(distance, dtype=np.float64)
    rgb = STEEPNESS_COLOURS[steepness_bin(normal[..., 2])].astype(np.float64) / 255.0
    alpha = np.where(d < 0.0, 0.0, 1.0 - np.minimum(d / STEEPNESS_FADE_DISTANCE, 1.0))
    return np.concatenate([rgb, alpha[..., None]], axis=-1)
