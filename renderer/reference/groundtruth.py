"""Exact CPU ground truth for cast shadows and ambient occlusion on a heightfield (REFERENCE.md section 7).

    DemRaster --from_dem--------------.
    tile source (DemTileSource, ...) --from_tiles--> Heightfield <--from_function-- analytic tests
                                 |
    horizon_angles(points x azimuths): exact walk over grid cells (or a march with ``step``)
          |                                        |
    cast_shadow(sun azimuth, elevation)    ambient_occlusion(normals, SSAO ball radius, K)
          '------> per_pixel(G-buffer positions, normals, mask) -> GroundTruth(shadow, ao) H x W
                        '--> GroundTruthCache: .npz per (scene, view, sun, radius, K)

Units: local metres, x east, y north, z up.  A DEM heightfield's ``LocalFrame`` maps world (Web
Mercator, z = alt / cos(lat)) to x, y = (Mercator - origin) * cos(lat0), z = alt: affine in x, y, exact
at lat0, the scale off by ~tan(lat0) * dy / R elsewhere (0.17 % 10 km north or south of 47 N).
Azimuths: degrees clockwise from north; elevations above the horizontal (as scene.sun).  The surface
is the bilinear interpolant of the nodes, clamped outside the grid (so a profile two rows deep is an
infinitely long canyon or ridge).

Accuracy: the walk is exact for that surface up to rounding (between grid-line crossings the surface
along a ray is a quadratic, whose best tangent is solved in closed form; where terrain leaves the SSAO
ball inside a cell the crossing is bisected, and leaving and re-entering within one cell gives a
lower bound).  The march samples true surface points, so its horizon is never above the exact one
and at most (S / 2 + |tan h|) * dt / t below in tangent (S = max |grad h|), plus what the first step
hides next to the point.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.terrain.dem import DemRaster
from shaderkit.renderer.terrain.demtiles import fill_nodata
from shaderkit.renderer.terrain.geo import (
    EARTH_RADIUS,
    TileId,
    latitude_of_y,
    lonlat_to_mercator,
    mercator_to_lonlat,
    tile_bounds,
    tile_for_world,
    tile_width,
)
from shaderkit.renderer.terrain.heights import TILE_SIZE

from .groundtruth_cache import GroundTruthCache  # noqa: F401  (part of this module's API)

_PAIRS_PER_PASS = 1 << 17  # point-azimuth pairs walked together: bounds the temporaries to a few MB
_BISECTIONS = 40  # locates where terrain leaves the SSAO ball to 1e-12 of a cell segment


def ssao_radius(distance):
    """The SSAO kernel radius in world units at camera distance ``distance`` (REFERENCE.md section 7)."""
    return np.asarray(distance, dtype=np.float64) / 10.0 + 20.0


def _cos_lat(world_y):
    return np.cos(np.radians(latitude_of_y(world_y)))


@dataclass(frozen=True)
class LocalFrame:
    """Local metres = (Web Mercator x, y - origin) * scale, z = altitude; scale = cos(lat0)."""

    origin_x: float
    origin_y: float
    scale: float

    @classmethod
    def at(cls, lat: float, lon: float) -> "LocalFrame":
        x, y = lonlat_to_mercator(lon, lat)
        return cls(float(x), float(y), math.cos(math.radians(lat)))

    def world_to_local(self, world) -> np.ndarray:
        w = np.asarray(world, dtype=np.float64)
        return np.stack([(w[..., 0] - self.origin_x) * self.scale, (w[..., 1] - self.origin_y) * self.scale,
                         w[..., 2] * _cos_lat(w[..., 1])], axis=-1)

    def local_to_world(self, local) -> np.ndarray:
        p = np.asarray(local, dtype=np.float64)
        y = self.origin_y + p[..., 1] / self.scale
        return np.stack([self.origin_x + p[..., 0] / self.scale, y, p[..., 2] / _cos_lat(y)], axis=-1)



def _lerp2(grid: np.ndarray, rows: np.ndarray, cols: np.ndarray, *, derivative: bool = False):
    """Bilinear at fractional node indices, clamped to the edge; with ``derivative`` also dh/drow, dh/dcol."""
    n_r, n_c = grid.shape
    r, c = np.clip(rows, 0.0, n_r - 1.0), np.clip(cols, 0.0, n_c - 1.0)
    r0, c0 = np.minimum(r.astype(np.intp), n_r - 2), np.minimum(c.astype(np.intp), n_c - 2)
    fr, fc = r - r0, c - c0
    flat, i = grid.ravel(), r0 * n_c + c0
    h00, h01, h10, h11 = flat[i], flat[i + 1], flat[i + n_c], flat[i + n_c + 1]
    bottom = h00 + fc * (h01 - h00)  # a + f (b - a): exact where a == b, so flat stays flat
    top = h10 + fc * (h11 - h10)
    value = bottom + fr * (top - bottom)
    if not derivative:
        return value
    inside_c = (cols > 0.0) & (cols < n_c - 1.0)  # outside the grid the clamped surface is flat
    d_col = ((h01 - h00) + fr * ((h11 - h10) - (h01 - h00))) * inside_c
    return value, (top - bottom) * ((rows > 0.0) & (rows < n_r - 1.0)), d_col


@dataclass(frozen=True, eq=False)
class Heightfield:
    """Heights (ny, nx) in metres at grid nodes (x0 + j * cell, y0 + i * cell): row 0 is SOUTH."""

    heights: np.ndarray
    x0: float
    y0: float
    cell: float
    name: str = "heightfield"
    frame: LocalFrame | None = None

    def __post_init__(self):
        h = np.array(self.heights, dtype=np.float64)
        if h.ndim != 2 or min(h.shape) < 2 or not np.all(np.isfinite(h)) or not 0.0 < self.cell < math.inf:
            raise UsageError(f"{self.name}: need finite heights of at least 2 x 2 (fill nodata first) and a "
                             f"positive cell, got {h.shape}, cell {self.cell}")
        h.flags.writeable = False
        object.__setattr__(self, "heights", h)

    @classmethod
    def from_function(cls, f: Callable, x_range, y_range, cell: float, name: str = "analytic") -> "Heightfield":
        """Nodes from ``x_range[0]`` to (at least) ``x_range[1]`` step ``cell``; heights = f(x, y) metres."""
        xs, ys = (lo + cell * np.arange(max(int(math.ceil((hi - lo) / cell - 1e-9)) + 1, 2))
                  for lo, hi in (x_range, y_range))
        gx, gy = np.meshgrid(xs, ys)
        return cls(np.broadcast_to(f(gx, gy), gx.shape), float(xs[0]), float(ys[0]), float(cell), name)

    @classmethod
    def from_dem(cls, dem: DemRaster, lat: float, lon: float, half_extent_m: float,
                 cell_m: float | None = None) -> "Heightfield":
        """A square around (lat, lon) resampled bilinearly (DEM cell centres, nodata filled) onto local
        metres; default cell = a quarter of the DEM's smaller cell (vs the DEM's own bilinear surface,
        Austria at 256 m: mean 1.8 m, p99 27 m; at 512 m: 14 m, 97 m).  ``from_tiles`` is exact."""
        frame = LocalFrame.at(lat, lon)
        if cell_m is None:
            cell_m = 0.25 * EARTH_RADIUS * math.radians(min(dem.cell_lat, dem.cell_lon * frame.scale))
        n = int(math.ceil(half_extent_m / cell_m))
        gx, gy = np.meshgrid(cell_m * np.arange(-n, n + 1), cell_m * np.arange(-n, n + 1))
        lon_, lat_ = mercator_to_lonlat(frame.origin_x + gx / frame.scale, frame.origin_y + gy / frame.scale)
        heights = _lerp2(fill_nodata(dem.heights).astype(np.float64), (dem.north - lat_) / dem.cell_lat - 0.5,
                         (lon_ - dem.west) / dem.cell_lon - 0.5)
        name = f"{dem.name}@{lat:.6f},{lon:.6f}+-{half_extent_m:g}m/{cell_m:g}m"
        return cls(heights, -n * cell_m, -n * cell_m, float(cell_m), name, frame)

    @classmethod
    def from_tiles(cls, source, lat: float, lon: float, half_extent_m: float, zoom: int) -> "Heightfield":
        """The renderer's own vertices: the 65 x 65 height tiles (1/8 m codes) of a tile source at
        ``zoom`` covering the square around (lat, lon), stitched on their shared borders.  They are a
        regular Mercator grid, so in local metres a regular grid of cell tile_width / 64 * cos(lat0)
        (the GPU triangulates each quad where this interpolates it bilinearly)."""
        frame, cells = LocalFrame.at(lat, lon), TILE_SIZE - 1
        span = half_extent_m / frame.scale
        lo = tile_for_world(frame.origin_x - span, frame.origin_y - span, zoom)
        hi = tile_for_world(frame.origin_x + span, frame.origin_y + span, zoom)
        grid = np.empty(((hi.y - lo.y + 1) * cells + 1, (hi.x - lo.x + 1) * cells + 1))
        for ty in range(lo.y, hi.y + 1):  # a loop over tiles
            for tx in range(lo.x, hi.x + 1):
                tile = source.fetch(TileId(zoom, tx, ty))
                if tile.empty or tile.height_rgb.shape[:2] != (TILE_SIZE, TILE_SIZE):
                    raise UsageError(f"tile {tile.tile} is empty or not 65 x 65: no heightfield from it")
                r, c = (ty - lo.y) * cells, (tx - lo.x) * cells
                grid[r:r + TILE_SIZE, c:c + TILE_SIZE] = tile.heights_m()[::-1]  # row 0 = south
        corner = tile_bounds(lo)
        x0, y0 = (corner.xmin - frame.origin_x) * frame.scale, (corner.ymin - frame.origin_y) * frame.scale
        name = f"{getattr(source, 'name', 'tiles')}@z{zoom}"
        return cls(grid, x0, y0, tile_width(zoom) / cells * frame.scale, name, frame)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    def _index(self, x, y):
        return (np.asarray(y, np.float64) - self.y0) / self.cell, (np.asarray(x, np.float64) - self.x0) / self.cell

    def sample(self, x, y) -> np.ndarray:
        return _lerp2(self.heights, *self._index(x, y))

    def normal(self, x, y) -> np.ndarray:
        """Unit normals (..., 3) of the bilinear surface (on a cell edge: the cell the index rounds to)."""
        _, d_row, d_col = _lerp2(self.heights, *self._index(x, y), derivative=True)
        n = np.stack([-d_col / self.cell, -d_row / self.cell, np.ones_like(d_col)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def fingerprint(self) -> str:
        """A scene id for the cache: the heights and the geometry."""
        digest = hashlib.sha256(self.heights.tobytes())
        digest.update(repr((self.shape, self.x0, self.y0, self.cell, self.frame)).encode())
        return digest.hexdigest()[:24]


def march_distances(max_distance: float, step: float, growth: float = 0.0) -> np.ndarray:
    """The march's samples: step, then increments max(step, growth * t), the last one max_distance."""
    if not (step > 0.0 and growth >= 0.0):
        raise UsageError(f"need step > 0 and growth >= 0, got step {step}, growth {growth}")
    t, out = step, []
    while t < max_distance:
        out.append(t)
        t += max(step, growth * t)
    return np.asarray(out + ([max_distance] if max_distance > 0.0 else []), dtype=np.float64)


def _room(reach, t):
    return np.sqrt(np.maximum(reach * reach - t * t, 0.0))


def _clipped(dz, t, reach, ball: bool):
    """Tangent dz / t of a surface point, or of its column's highest point inside the ball (-inf: none)."""
    if not ball:
        return np.where(t <= reach, dz / t, -np.inf)
    room = _room(reach, t)  # the column z' <= h meets the ball where h >= z - room, tops out at z + room
    return np.where((t <= reach) & (dz >= -room), np.minimum(dz, room) / t, -np.inf)


def _march_tangents(hf, x, y, z, dx, dy, reach, ball, step, growth) -> np.ndarray:
    best = np.full(len(x), -np.inf)
    for t in march_distances(float(reach.max(initial=0.0)), step, growth):
        np.maximum(best, _clipped(hf.sample(x + t * dx, y + t * dy) - z, t, reach, ball), out=best)
    return best


def _segment_max(t_a, t_b, h_a, h_m, h_b, z, reach, ball) -> np.ndarray:
    """Max over (t_a, t_b] of the clipped tangent of q(t), the quadratic through the three samples."""
    ok = t_b > t_a
    span = np.where(ok, t_b - t_a, 1.0)
    q2 = np.where(ok, 2.0 * (h_a - 2.0 * h_m + h_b) / (span * span), 0.0)
    q1 = np.where(ok, (h_b - h_a) / span, 0.0) - q2 * span

    def dz(t, i=slice(None)):
        s = t - t_a[i]
        return h_a[i] + (q1[i] + q2[i] * s) * s - z[i]

    def at(t, where):
        return np.where(where, _clipped(dz(t), np.where(where, t, 1.0), reach, ball), -np.inf)
    # (q(t) - z) / t = q2 t + const + p / t with p = q(0) - z: an interior maximum where p, q2 < 0
    p = dz(np.zeros_like(t_a))
    t_star = np.sqrt(np.divide(p, q2, out=np.zeros_like(p), where=(q2 < 0) & (p < 0)))
    inside = ok & (t_star > t_a) & (t_star < t_b)
    value = np.maximum(at(t_b, ok), at(t_star, inside))
    # from the point itself (t -> 0): the slope on the surface, +inf under it
    on = np.abs(h_a - z) <= 1e-9 * (1.0 + np.abs(z))
    value = np.where(ok & (t_a == 0.0), np.maximum(value, np.where(on, q1, np.where(h_a > z, np.inf, -np.inf))),
                     value)
    if not ball:
        return value
    # terrain leaving the ball through its top (tangent room / t: best where it crosses) or bottom
    # (best at its last point inside): bisect the first bracket among t_a < t* < t_b that changes side
    points = [t_a, np.where(inside, t_star, t_b), t_b]
    for top in (True, False):
        def before(t, i=slice(None)):
            d, room = dz(t, i), _room(reach[i], t)
            return d < room if top else d >= -room
        for lo_t, hi_t in zip(points[:-1], points[1:]):
            idx = np.flatnonzero(ok & (hi_t > lo_t) & before(lo_t) & ~before(hi_t))
            lo, hi = lo_t[idx], hi_t[idx]
            for _ in range(_BISECTIONS if idx.size else 0):
                mid = 0.5 * (lo + hi)
                b = before(mid, idx)
                lo, hi = np.where(b, mid, lo), np.where(b, hi, mid)
            t = hi if top else lo
            found = np.where(t > 0, _clipped(dz(t, idx), np.where(t > 0, t, 1.0), reach[idx], True), -np.inf)
            value[idx] = np.maximum(value[idx], found)
    return value


def _beyond(origin, t, direction, lo, hi, cell):
    """Whether the crossing at t lies past the grid's last line in the direction of travel."""
    with np.errstate(invalid="ignore"):  # inf * 0 on axis-parallel rays: those never cross anyway
        coord = origin + t * direction
    return ((direction > 0) & (coord > hi + 1e-6 * cell)) | ((direction < 0) & (coord < lo - 1e-6 * cell))


def _cell_tangents(hf, x, y, z, dx, dy, reach, ball) -> np.ndarray:
    """Exact per cell: walk the ray's grid-line crossings (Amanatides and Woo 1987); between two, the
    bilinear surface along the ray is a quadratic, whose best tangent ``_segment_max`` solves."""
    n, c = len(x), hf.cell
    lines = [(hf.x0, hf.x0 + c * (hf.shape[1] - 1)), (hf.y0, hf.y0 + c * (hf.shape[0] - 1))]
    walk = []
    for o, d, (o0, _) in ((x, dx, lines[0]), (y, dy, lines[1])):
        u = (o - o0) / c
        step = np.divide(c, np.abs(d), out=np.full(n, np.inf), where=d != 0)
        walk += [step, np.multiply(np.where(d > 0, np.floor(u) + 1.0 - u, u - np.floor(u)), step,
                                   out=np.full(n, np.inf), where=d != 0)]
    best, live = np.full(n, -np.inf), np.arange(n)  # ``state`` holds the pairs still walking
    state = [x, y, z, dx, dy, reach, *walk, np.zeros(n), hf.sample(x, y)]
    while live.size:
        x, y, z, dx, dy, reach, step_x, next_x, step_y, next_y, t_a, h_a = state
        t_b = np.minimum(np.minimum(next_x, next_y), reach)
        t_m = 0.5 * (t_a + t_b)
        h_b = hf.sample(x + t_b * dx, y + t_b * dy)
        value = _segment_max(t_a, t_b, h_a, hf.sample(x + t_m * dx, y + t_m * dy), h_b, z, reach, ball)
        best[live] = np.maximum(best[live], value)
        on_x = next_x <= next_y
        next_x, next_y = np.where(on_x, next_x + step_x, next_x), np.where(on_x, next_y, next_y + step_y)
        # past the grid's last line the clamped surface has no kinks across it: stop crossing it
        next_x[_beyond(x, next_x, dx, *lines[0], c)] = np.inf
        next_y[_beyond(y, next_y, dy, *lines[1], c)] = np.inf
        keep = t_b < reach
        state = [x, y, z, dx, dy, reach, step_x, next_x, step_y, next_y, t_b, h_b]
        if not keep.all():
            state, live = [a[keep] for a in state], live[keep]
    return best


def _horizon_tangents(hf, points, azimuths_deg, max_distance, step, growth, ball) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    az = np.radians(np.atleast_1d(np.asarray(azimuths_deg, dtype=np.float64)))
    n, k = len(points), len(az)
    reach = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (n,))
    if not np.all((reach >= 0.0) & (reach < np.inf)):
        raise UsageError("max_distance (radius) must be finite and >= 0")
    directions = np.stack([np.sin(az), np.cos(az)], axis=-1)
    out = np.empty((n, k))
    block = max(_PAIRS_PER_PASS // k, 1)
    for lo in range(0, n, block):  # blocks of points, all their azimuths vectorised together
        s = slice(lo, lo + block)
        m = len(points[s])
        args = (hf, *np.repeat(points[s], k, axis=0).T, *np.tile(directions, (m, 1)).T,
                np.repeat(reach[s], k), ball)
        best = _cell_tangents(*args) if step is None else _march_tangents(*args, float(step), growth)
        out[s] = best.reshape(m, k)
    return out


def horizon_angles(hf: Heightfield, points, azimuths, max_distance, step: float | None = None, *,
                   growth: float = 0.0, ball: bool = False) -> np.ndarray:
    """Horizon elevation (N, A) in degrees seen from points (N, 3) along azimuths (A,) degrees.

    Terrain up to horizontal distance ``max_distance`` (scalar or per point) counts; with ``ball``
    only terrain inside the sphere of that radius (SSAO's neighbourhood); -90 where none counts, 90
    from under the surface.  ``step`` None: the exact walk; else the march with that step and ``growth``.
    """
    return np.degrees(np.arctan(_horizon_tangents(hf, points, azimuths, max_distance, step, growth, ball)))


def cast_shadow(hf: Heightfield, points, sun_azimuth: float, sun_elevation: float, *,
                max_distance: float | None = None, step: float | None = None, growth: float = 0.0) -> np.ndarray:
    """(N,) bool: the sun is hidden, i.e. the horizon towards it is above its elevation.

    This includes self-shadow (a slope turned away from the sun: the horizon's limit at the point
    is the slope).  The default reach is exact: beyond (max height - z) / tan(elevation) no terrain
    reaches the ray.  A sun at or below the horizon shadows everything.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if sun_elevation <= 0.0:
        return np.ones(len(points), dtype=bool)
    tan_sun = math.tan(math.radians(min(float(sun_elevation), 90.0)))
    if max_distance is None:
        max_distance = np.maximum(hf.heights.max() - points[:, 2], 0.0) / tan_sun
    return _horizon_tangents(hf, points, [sun_azimuth], max_distance, step, growth, False)[:, 0] > tan_sun


def _slice_integral(a: np.ndarray, b: np.ndarray, e: np.ndarray) -> np.ndarray:
    # int_e^{pi/2} (a cos e' + b sin e') cos e' de': the cosine-weighted sky of one azimuth slice above e
    return a * (0.25 * math.pi - 0.5 * e - 0.25 * np.sin(2.0 * e)) + 0.5 * b * np.cos(e) ** 2


def ambient_occlusion(hf: Heightfield, points, normals, radius, directions: int = 16, *,
                      step: float | None = None, growth: float = 0.0) -> np.ndarray:
    """Cosine-weighted sky visibility (N,) in [0, 1] (1 = unoccluded) from terrain inside ``radius`` m.

    V = (1/pi) int over unoccluded omega with n.omega > 0 of n.omega d omega.  At azimuth phi and
    elevation e (d omega = cos e de dphi), n.omega = a cos e + b sin e with a = n_h . d(phi), b = n_z.
    The point sees the sky above e0 = max(h, e_t): h = the horizon inside the ball, e_t = -atan2(a, b)
    where the tangent plane cuts the slice.  The slice integral is a (pi/4 - e0/2 - sin(2 e0)/4) +
    b cos^2(e0) / 2 (vertical normal: cos^2(h) / 2, i.e. the fraction cos^2 h).  With theta = pi/2 - e
    it is GTAO's inner integral 1/4 (-cos(2 theta - gamma) + cos gamma + 2 theta sin gamma) times the
    projected normal length (Jimenez et al. 2016, "Practical Real-Time Strategies for Accurate Indirect
    Occlusion", eq. 10), on half-slices about world up (phi in [0, 2 pi)) instead of the view vector.
    K azimuths from north, equally spaced; the sum is divided by the same sum without occluders
    (exactly 1 on open ground for any normal).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    if directions < 1:
        raise UsageError(f"need at least one AO direction, got {directions}")
    az = 360.0 * np.arange(directions) / directions
    h = np.arctan(_horizon_tangents(hf, points, az, radius, step, growth, True))
    phi = np.radians(az)
    a = n[:, :1] * np.sin(phi) + n[:, 1:2] * np.cos(phi)
    b = np.broadcast_to(n[:, 2:], a.shape)
    e_t = -np.arctan2(a, b)
    visible = _slice_integral(a, b, np.maximum(h, e_t)).sum(axis=1)
    open_sky = _slice_integral(a, b, e_t).sum(axis=1)
    return np.clip(np.divide(visible, open_sky, out=np.zeros_like(visible), where=open_sky > 0.0), 0.0, 1.0)


class GroundTruth(NamedTuple):
    """H x W float64: ``shadow`` 1 = sun hidden, 0 = lit; ``ao`` visibility; NaN off the terrain."""

    shadow: np.ndarray
    ao: np.ndarray


def per_pixel(hf: Heightfield, world_positions, normals, mask, *, sun: tuple[float, float] | None = None,
              radius=None, directions: int = 16, step: float | None = None, growth: float = 0.0,
              snap: bool = True) -> GroundTruth:
    """Ground truth for the terrain pixels (``mask``) of a view; NaN elsewhere and for what is not asked.

    ``world_positions`` (H, W, 3): Web Mercator world for a DEM heightfield (converted by its frame),
    the heightfield's own metres for an analytic one.  ``sun`` = (azimuth, elevation) degrees;
    ``radius`` world units, scalar or (H, W) (e.g. ``ssao_radius(distance)``); ``normals`` (H, W, 3)
    (world normals are local ones: Mercator is conformal and z scales with it), None for the
    heightfield's own.  ``snap`` puts each point on the heightfield, so a rendered
    surface a little below it (LOD, float32) does not occlude itself.
    """
    world, mask = np.asarray(world_positions, dtype=np.float64), np.asarray(mask, dtype=bool)
    if world.shape[:2] != mask.shape or world.shape[2:] != (3,):
        raise UsageError(f"positions {world.shape} and mask {mask.shape} must be (H, W, 3) and (H, W)")
    picked = world[mask]
    points = hf.frame.world_to_local(picked) if hf.frame is not None else picked.copy()
    if snap:
        points[:, 2] = hf.sample(points[:, 0], points[:, 1])
    shadow, ao = np.full(mask.shape, np.nan), np.full(mask.shape, np.nan)
    if sun is not None:
        shadow[mask] = cast_shadow(hf, points, sun[0], sun[1], step=step, growth=growth)
    if radius is not None:
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), mask.shape)[mask]
        if hf.frame is not None:
            r = r * _cos_lat(picked[:, 1])  # world units -> metres
        n = hf.normal(points[:, 0], points[:, 1]) if normals is None else np.asarray(normals, np.float64)[mask]
        ao[mask] = ambient_occlusion(hf, points, n, r, directions, step=step, growth=growth)
    return GroundTruth(shadow, ao)
