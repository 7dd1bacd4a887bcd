"""Picking math: the read-back distance codes (G-buffer attachment 3, R32UI) -> world point, lat/lon/alt.

The original writes ``u = uint(log(d) / 13 * 4294967295)`` (float32 on the GPU), valid only for
1 <= d < e^13 = 442413.39 world units: outside, float -> uint is undefined.  Here that range is
explicit: the G-buffer is cleared to 0, so code 0 is sky (no hit; d <= 1 cannot be drawn with
near = 1, so it is not lost), and the guarded shader writes 0xFFFFFFFF for d >= e^13
("beyond range": the distance is only known to be at least e^13).  The original had no sky
test: it decoded 0 as a hit 1 unit in front of the camera.

Because the GPU computes the code in float32 (log, divide, multiply), only about 24 of the 32
bits carry information: the round trip's relative error reaches 9.4e-7 (0.7 mm at 1 km, 0.4 m at
400 km; measured in tests/renderer/test_picking.py).

Without the range limit: ``FLOAT32_BITS`` (``floatBitsToUint(d)``; exact float32 distance,
relative error 6e-8, any distance), or ``LogDistanceCodec`` with a wider range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shaderkit.renderer.errors import DistanceRangeError, UsageError
from shaderkit.renderer.terrain.geo import world_to_lat_lon_alt

from .camera import Camera

SKY_CODE = 0
BEYOND_CODE = 0xFFFFFFFF
ORIGINAL_LOG_RANGE = 13.0
ORIGINAL_MAX_DISTANCE = math.exp(ORIGINAL_LOG_RANGE)  # 442413.39


class LogDistanceCodec:
    """u = uint((ln d - ln d_min) / (ln d_max - ln d_min) * 4294967295), evaluated in float32 like
    the GPU.  The default range (1, e^13) is the original's encoding."""

    def __init__(self, d_min: float = 1.0, d_max: float = ORIGINAL_MAX_DISTANCE, name: str | None = None):
        if not 0.0 < d_min < d_max < math.inf:
            raise UsageError(f"need 0 < d_min < d_max < inf, got {d_min}, {d_max}")
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        self.log_min = math.log(d_min)
        self.log_range = math.log(d_max) - self.log_min
        self.name = name or f"log32[{d_min:g}, {d_max:g}]"

    def encode(self, distance, strict: bool = False) -> np.ndarray:
        """Distances -> uint32 codes; below d_min (and NaN) -> 0, from d_max on -> 0xFFFFFFFF.
        ``strict=True`` raises DistanceRangeError instead."""
        d = np.asarray(distance, dtype=np.float64)
        below = ~(d >= self.d_min)
        beyond = d >= self.d_max
        if strict and (below.any() or beyond.any()):
            bad = d[below | beyond].ravel()[0]
            raise DistanceRangeError(f"distance {bad} outside [{self.d_min:g}, {self.d_max:g}) of {self.name}")
        f32 = np.float32
        with np.errstate(invalid="ignore", divide="ignore"):
            x = (np.log(np.where(below, f32(1.0), d).astype(f32)) - f32(self.log_min)) / f32(self.log_range)
        x = np.clip(x.astype(f32), f32(0.0), f32(1.0))
        scaled = (x * f32(4294967295.0)).astype(np.float64)  # float32 product, as on the GPU
        code = np.minimum(scaled, 4294967295.0).astype(np.uint32)
        code = np.where(below, np.uint32(SKY_CODE), code)
        return np.where(beyond | (x >= f32(1.0)), np.uint32(BEYOND_CODE), code).astype(np.uint32)

    def decode(self, code) -> np.ndarray:
        """uint32 codes -> distances (float64): NaN for sky (0), +inf for beyond range."""
        u = np.asarray(code).astype(np.float64)
        d = np.exp(self.log_min + u / 4294967295.0 * self.log_range)
        d = np.where(u == SKY_CODE, np.nan, d)
        return np.where(u == BEYOND_CODE, np.inf, d)


class Float32BitsCodec:
    """u = floatBitsToUint(d): the float32 distance itself.  0 (= +0.0, the clear value) is sky;
    +inf bits are beyond range; no other limit."""

    name = "float32-bits"
    d_min = 0.0
    d_max = math.inf

    def encode(self, distance, strict: bool = False) -> np.ndarray:
        d = np.asarray(distance, dtype=np.float64)
        if strict and not np.all(d > 0.0):
            raise DistanceRangeError(f"distance {d[~(d > 0.0)].ravel()[0]} is not positive")
        with np.errstate(over="ignore"):
            bits = np.where(d > 0.0, d, 0.0).astype(np.float32).view(np.uint32)
        return bits

    def decode(self, code) -> np.ndarray:
        u = np.asarray(code, dtype=np.uint32)
        d = u.view(np.float32).astype(np.float64)
        return np.where(u == SKY_CODE, np.nan, np.where(np.isnan(d), np.nan, d))


ORIGINAL_LOG = LogDistanceCodec(name="log32 (original)")
WIDE_LOG = LogDistanceCodec(1e-2, 1e8, name="log32 [0.01, 1e8]")
FLOAT32_BITS = Float32BitsCodec()


@dataclass(frozen=True, eq=False)
class PickResult:
    """``status``: 'hit', 'sky' (nothing drawn there) or 'beyond_range' (further than the codec's
    d_max; ``distance`` is then that lower bound and there is no point)."""

    status: str
    distance: float | None = None
    world: np.ndarray | None = None
    lat: float | None = None
    lon: float | None = None
    alt: float | None = None

    @property
    def hit(self) -> bool:
        return self.status == "hit"


def pick(camera: Camera, ndc, code: int, codec=ORIGINAL_LOG) -> PickResult:
    """The world point behind NDC (x, y) from its read-back code: camera + ray * distance."""
    code = int(code)
    if not 0 <= code <= 0xFFFFFFFF:
        raise UsageError(f"read-back code {code} is not a uint32")
    distance = float(codec.decode(np.uint32(code)))
    if math.isnan(distance):
        return PickResult("sky")
    if math.isinf(distance):
        return PickResult("beyond_range", distance=codec.d_max)
    world = camera.position + camera.ray_direction(np.asarray(ndc, dtype=np.float64)) * distance
    lat, lon, alt = (float(v) for v in world_to_lat_lon_alt(world))
    return PickResult("hit", distance, world, lat, lon, alt)
