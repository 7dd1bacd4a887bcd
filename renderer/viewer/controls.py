"""The viewer's camera controller: orbit, pan, zoom, move and fly-to, in float64 world metres.

Every operation changes ``position`` and ``target`` (float64 numpy); ``camera`` builds the
``scene.camera.Camera`` the pipeline draws (camera-relative on the GPU, as in ``render``).

- orbit (left drag): about a pivot, the picked point under the cursor where the drag began:
  yaw about world up, pitch about the camera's right axis, the pitch kept within 85 degrees of
  the horizon either way so the view never turns over;
- pan (right drag): the camera and target move in the view plane by the pixels dragged at the
  pivot's distance, so the picked point stays under the cursor;
- zoom (wheel): towards (or away from) the point under the cursor by a factor per notch, never
  nearer than ``MIN_DISTANCE`` to it;
- move (WASD / arrows, PageUp / PageDown): along the horizontal view direction, sideways and up,
  a step proportional to the distance of what is at the screen's centre;
- fly_to (preset keys): smooth-step interpolation of position and target over ``FLY_SECONDS``,
  lifted into an arc over long distances.
"""

from __future__ import annotations

import math

import numpy as np

from shaderkit.renderer.scene.camera import Camera

ORBIT_DEG_PER_PX = 0.3
MAX_PITCH_DEG = 85.0
ZOOM_PER_NOTCH = 0.8          # one notch forward: 80 % of the distance to the point remains
MIN_DISTANCE = 5.0            # metres
MOVE_FRACTION = 0.05          # one key step: 5 % of the distance to the screen's centre point
FLY_SECONDS = 1.0
_UP = np.array([0.0, 0.0, 1.0])


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation of ``v`` about unit ``axis`` by ``angle`` radians (float64)."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1.0 - c)


def _smoothstep(t: float) -> float:
    t = min(max(t, 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


class CameraController:
    def __init__(self, camera: Camera):
        self.position = np.array(camera.position, dtype=np.float64)
        self.target = np.array(camera.target, dtype=np.float64)
        self.viewport = camera.viewport
        self.fov_deg, self.near, self.far = camera.fov_deg, camera.near, camera.far
        self._flight = None   # (start time, from position, from target, to position, to target)

    # -- the camera ----------------------------------------------------------------------------
    @property
    def camera(self) -> Camera:
        return Camera(self.position, self.target, self.viewport, self.fov_deg, self.near, self.far)

    def set_viewport(self, viewport) -> None:
        self.viewport = tuple(int(v) for v in viewport)

    @property
    def forward(self) -> np.ndarray:
        d = self.target - self.position
        return d / np.linalg.norm(d)

    def _right(self) -> np.ndarray:
        f = self.forward
        r = np.cross(f, _UP)
        n = np.linalg.norm(r)
        return r / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])

    def _pivot(self, pivot) -> np.ndarray:
        if pivot is None:  # nothing under the cursor (sky): the look-at point
            return self.target.copy()
        return np.asarray(pivot, dtype=np.float64)

    # -- mouse ---------------------------------------------------------------------------------
    def orbit(self, pivot, dx: float, dy: float) -> None:
        """Rotate about ``pivot`` (world point, or None for the look-at point) by a drag."""
        self._flight = None
        p = self._pivot(pivot)
        yaw = -math.radians(dx * ORBIT_DEG_PER_PX)
        pitch = -math.radians(dy * ORBIT_DEG_PER_PX)
        f = self.forward
        current = math.asin(max(-1.0, min(1.0, f @ _UP)))  # elevation of the view direction
        limit = math.radians(MAX_PITCH_DEG)
        pitch = min(max(current + pitch, -limit), limit) - current
        right = self._right()
        pos, tgt = self.position - p, self.target - p
        pos, tgt = _rotate(pos, right, pitch), _rotate(tgt, right, pitch)
        pos, tgt = _rotate(pos, _UP, yaw), _rotate(tgt, _UP, yaw)
        self.position, self.target = p + pos, p + tgt

    def pan(self, pivot, dx: float, dy: float) -> None:
        """Move in the view plane so the point at ``pivot``'s distance follows the cursor."""
        self._flight = None
        p = self._pivot(pivot)
        distance = max(float(np.linalg.norm(p - self.position)), MIN_DISTANCE)
        per_px = 2.0 * distance * math.tan(math.radians(self.fov_deg) / 2.0) / self.viewport[1]
        right = self._right()
        up = np.cross(right, self.forward)
        delta = (-dx * right + dy * up) * per_px
        self.position, self.target = self.position + delta, self.target + delta

    def zoom(self, point, notches: float) -> None:
        """Towards ``point`` (None: the look-at point) by ``ZOOM_PER_NOTCH`` per notch; negative
        notches move away."""
        self._flight = None
        p = self._pivot(point)
        offset = self.position - p
        distance = float(np.linalg.norm(offset))
        if distance <= 0.0:
            return
        new = max(distance * ZOOM_PER_NOTCH ** notches, MIN_DISTANCE)
        delta = offset * (new / distance - 1.0)
        self.position, self.target = self.position + delta, self.target + delta

    # -- keys ----------------------------------------------------------------------------------
    def move(self, forward: float, right: float, up: float, reference_distance: float | None) -> None:
        """One step (units of ``MOVE_FRACTION`` times ``reference_distance``, default 1 km)."""
        self._flight = None
        step = MOVE_FRACTION * (reference_distance if reference_distance and
                                math.isfinite(reference_distance) else 1000.0)
        f = self.forward.copy()
        f[2] = 0.0
        n = np.linalg.norm(f)
        f = f / n if n > 1e-9 else np.cross(_UP, self._right())
        delta = (forward * f + right * self._right() + up * _UP) * step
        self.position, self.target = self.position + delta, self.target + delta

    # -- fly-to --------------------------------------------------------------------------------
    def fly_to(self, position, target, now: float, seconds: float = FLY_SECONDS) -> None:
        self._flight = (now, seconds, self.position.copy(), self.target.copy(),
                        np.asarray(position, dtype=np.float64), np.asarray(target, dtype=np.float64))

    @property
    def flying(self) -> bool:
        return self._flight is not None

    def update(self, now: float) -> bool:
        """Advance a flight to ``now``; True while one is under way (the frame must be redrawn)."""
        if self._flight is None:
            return False
        start, seconds, p0, t0, p1, t1 = self._flight
        u = 1.0 if seconds <= 0 else (now - start) / seconds
        s = _smoothstep(u)
        lift = 0.25 * float(np.linalg.norm(p1[:2] - p0[:2])) * math.sin(math.pi * min(max(u, 0.0), 1.0))
        position = p0 + (p1 - p0) * s + _UP * lift
        target = t0 + (t1 - t0) * s
        if np.linalg.norm(target - position) > 1e-6:
            self.position, self.target = position, target
        if u >= 1.0:
            self.position, self.target = p1.copy(), t1.copy()
            self._flight = None
        return True
